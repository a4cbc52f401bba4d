use crate::{
    DenseEmbedder, DepthModel, FlowModel, IntrinsicsModel, LanguageAdaptor, Manifest, ModelError,
    TextEncoder,
};

/// Every model a manifest names, opened, with one line per role saying what runs.
#[derive(Debug, Default)]
pub struct Models {
    /// Dense embeddings; `None`: the built-in descriptor (not language-aligned).
    pub embeddings: Option<DenseEmbedder>,
    /// Language adaptor; `None`: embeddings are scored against text as they are.
    pub adaptor: Option<LanguageAdaptor>,
    /// Text encoder; `None`: no text queries (query by example only).
    pub text: Option<TextEncoder>,
    /// Monocular depth; `None`: no depth prior.
    pub depth: Option<DepthModel>,
    /// Learned flow; `None`: the built-in flow operator.
    pub flow: Option<FlowModel>,
    /// Intrinsics estimator; `None`: the warm-up's focal sweep.
    pub intrinsics: Option<IntrinsicsModel>,
    /// What runs for each role, for the start-up log.
    pub notes: Vec<String>,
}

impl Models {
    /// Opens every role of `manifest`. A named model that fails to load is an error (the
    /// user asked for it); a role left out falls back to its built-in default, noted once.
    /// The text encoder falls back to the built-in MiniLM when it is installed.
    pub fn open(manifest: &Manifest) -> Result<Self, ModelError> {
        let mut m = Self::default();
        match &manifest.embeddings {
            Some(spec) => {
                let e = DenseEmbedder::open(spec, manifest)?;
                m.notes.push(format!(
                    "embeddings: {} ({}-d on a {}×{} grid)",
                    spec.file.display(),
                    e.dim(),
                    e.native_grid().0,
                    e.native_grid().1
                ));
                m.embeddings = Some(e);
            }
            None => m.notes.push(
                "embeddings: none configured, built-in descriptor (not language-aligned: query by example)"
                    .into(),
            ),
        }
        match &manifest.language_adaptor {
            Some(spec) => {
                let a = LanguageAdaptor::open(spec, manifest)?;
                m.notes.push(format!(
                    "language adaptor: {} ({} → {})",
                    spec.file.display(),
                    a.in_dim(),
                    a.out_dim()
                ));
                m.adaptor = Some(a);
            }
            None => m
                .notes
                .push("language adaptor: none, embeddings scored against text as they are".into()),
        }
        let text = match &manifest.text_encoder {
            Some(spec) => Some((
                TextEncoder::open(spec, manifest)?,
                spec.file.display().to_string(),
            )),
            None => TextEncoder::minilm()
                .ok()
                .map(|t| (t, "built-in all-MiniLM-L6-v2".to_string())),
        };
        match text {
            Some((t, name)) => {
                m.notes.push(format!("text encoder: {name} ({}-d)", t.dim()));
                m.text = Some(t);
            }
            None => m.notes.push(
                "text encoder: none (run `bash scripts/setup.sh --deps` for MiniLM): no text queries".into(),
            ),
        }
        match &manifest.depth {
            Some(spec) => {
                let d = DepthModel::open(spec, manifest)?;
                m.notes
                    .push(format!("depth: {} ({:?})", spec.file.display(), d.kind()));
                m.depth = Some(d);
            }
            None => m
                .notes
                .push("depth: none configured, no depth prior".into()),
        }
        match &manifest.flow {
            Some(spec) => {
                m.flow = Some(FlowModel::open(spec, manifest)?);
                m.notes.push(format!(
                    "flow: {} (opened; the tracker still runs the built-in operator)",
                    spec.file.display()
                ));
            }
            None => m.notes.push("flow: built-in".into()),
        }
        match &manifest.intrinsics {
            Some(spec) => {
                m.intrinsics = Some(IntrinsicsModel::open(spec, manifest)?);
                m.notes.push(format!(
                    "intrinsics: {} seeds the camera, BA refines it",
                    spec.file.display()
                ));
            }
            None => m
                .notes
                .push("intrinsics: none, focal length from the warm-up's sweep".into()),
        }
        Ok(m)
    }
}
