//! The adapters on the tiny models and the real MiniLM that `scripts/setup.sh --deps`
//! builds under `.models`, against references computed by numpy (scripts/models.py).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_models::{
    AdaptorSpec, DenseLayout, DenseSpec, DepthKind, DepthSpec, FlowModel, FlowSpec, IntrinsicsKind,
    IntrinsicsModel, IntrinsicsSpec, LanguageAdaptor, Manifest, ModelError, Models, Pooling,
    TextEncoder, TextSpec, runtime,
};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn models_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.models");
    assert!(
        dir.join("tiny/reference.json").is_file() && dir.join("minilm/reference.json").is_file(),
        "{}: models missing; build them with: bash scripts/setup.sh --deps",
        dir.display()
    );
    dir
}

fn reference(rel: &str) -> Value {
    let text = std::fs::read_to_string(models_dir().join(rel)).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn tiny_manifest() -> Manifest {
    Manifest {
        dir: models_dir().join("tiny"),
        ..Manifest::default()
    }
}

/// The test frame of scripts/models.py (`test_image`), RGB8 row-major.
fn test_image(w: usize, h: usize) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                rgb.push(((x * 7 + y * 13 + c * 29 + (x * y) % 17) % 256) as u8);
            }
        }
    }
    rgb
}

fn dense_spec(file: &str) -> DenseSpec {
    let r = reference("tiny/reference.json");
    let (m, s) = (
        r["mean"].as_f64().unwrap() as f32,
        r["std"].as_f64().unwrap() as f32,
    );
    DenseSpec {
        file: file.into(),
        input_size: [64, 48],
        mean: [m; 3],
        std: [s; 3],
        layout: DenseLayout::Nchw,
        output: String::new(),
    }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn dense_embeddings_match_numpy() {
    let r = reference("tiny/reference.json");
    let mut e =
        rvipe_models::DenseEmbedder::open(&dense_spec("embed.onnx"), &tiny_manifest()).unwrap();
    let c = r["embed"]["channels"].as_u64().unwrap() as usize;
    assert_eq!(e.dim(), c);
    assert_eq!(e.native_grid(), (8, 6));
    let mut out = vec![0.0; 8 * 6 * c];
    e.embed(&test_image(64, 48), 64, 48, &mut out).unwrap();
    // The reference is channel-major; the adapter writes pixel-major.
    let want = floats(&r["embed"]["features"]);
    let mut got = vec![0.0; want.len()];
    for p in 0..48 {
        for k in 0..c {
            got[k * 48 + p] = out[p * c + k];
        }
    }
    assert!(
        max_abs_diff(&got, &want) < 1e-4,
        "{}",
        max_abs_diff(&got, &want)
    );

    // A frame of another size is resized to the model and resampled to its own grid.
    let mut big = vec![0.0; 16 * 12 * c];
    e.embed(&test_image(128, 96), 128, 96, &mut big).unwrap();
    assert!(big.iter().all(|v| v.is_finite()));
    // Wrong buffers are errors, not panics.
    assert!(matches!(
        e.embed(&test_image(64, 48), 64, 40, &mut out),
        Err(ModelError::Buffer { .. })
    ));
    assert!(matches!(
        e.embed(&test_image(64, 48), 64, 48, &mut big),
        Err(ModelError::Buffer { .. })
    ));
}

#[test]
fn nan_output_is_a_clear_error_and_the_adapter_goes_on() {
    // This model multiplies by sqrt(mean(image) + 1): NaN on a dark frame.
    let mut e =
        rvipe_models::DenseEmbedder::open(&dense_spec("embed_nan.onnx"), &tiny_manifest()).unwrap();
    let mut out = vec![0.0; 8 * 6 * e.dim()];
    let err = e
        .embed(&vec![0u8; 64 * 48 * 3], 64, 48, &mut out)
        .unwrap_err();
    assert!(matches!(err, ModelError::NonFinite { count, total, .. } if count == total));
    assert!(err.to_string().contains("NaN"));
    // The next (good) frame goes through.
    e.embed(&test_image(64, 48), 64, 48, &mut out).unwrap();
    assert!(out.iter().all(|v| v.is_finite()));
}

#[test]
fn language_adaptor_matches_numpy_in_any_batch_size() {
    let r = &reference("tiny/reference.json")["adaptor"];
    let (rows, dim) = (
        r["rows"].as_u64().unwrap() as usize,
        r["dim"].as_u64().unwrap() as usize,
    );
    let input = floats(&r["input"]);
    let want = floats(&r["output"]);
    for batch in [4096, 2] {
        let spec = AdaptorSpec {
            file: "adaptor.onnx".into(),
            output: String::new(),
            batch,
        };
        let mut a = LanguageAdaptor::open(&spec, &tiny_manifest()).unwrap();
        assert_eq!((a.in_dim(), a.out_dim()), (input.len() / rows, dim));
        let mut out = vec![0.0; rows * dim];
        a.project(&input, &mut out).unwrap();
        assert!(max_abs_diff(&out, &want) < 1e-4);
        assert!(a.project(&input[1..], &mut out).is_err());
    }
}

#[test]
fn depth_matches_numpy_and_says_what_it_is() {
    let r = reference("tiny/reference.json");
    let spec = DepthSpec {
        file: "depth.onnx".into(),
        input_size: [64, 48],
        mean: [0.5; 3],
        std: [0.25; 3],
        kind: DepthKind::Metric,
        output: String::new(),
    };
    let mut d = rvipe_models::DepthModel::open(&spec, &tiny_manifest()).unwrap();
    assert_eq!(d.kind(), DepthKind::Metric);
    let mut out = vec![0.0; 64 * 48];
    d.predict(&test_image(64, 48), 64, 48, 64, 48, &mut out)
        .unwrap();
    assert!(max_abs_diff(&out, &floats(&r["depth"]["depth"])) < 1e-4);
    // On the 8-pixel grid.
    let mut grid = vec![0.0; 8 * 6];
    d.predict(&test_image(64, 48), 64, 48, 8, 6, &mut grid)
        .unwrap();
    assert!(grid.iter().all(|v| *v > 0.0));
}

fn minilm() -> TextEncoder {
    let _ = models_dir();
    TextEncoder::minilm().unwrap()
}

#[test]
fn minilm_matches_the_numpy_reference_and_its_tokens() {
    let r = reference("minilm/reference.json");
    let sentences = r["sentences"].as_array().unwrap();
    let texts: Vec<&str> = sentences
        .iter()
        .map(|s| s["text"].as_str().unwrap())
        .collect();
    let mut enc = minilm();
    assert_eq!(enc.dim(), 384);
    // All at once: padded to the longest and pooled with the mask.
    let mut out = vec![0.0; texts.len() * 384];
    enc.encode(&texts, &mut out).unwrap();
    for (i, s) in sentences.iter().enumerate() {
        let ids: Vec<u32> = s["ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        assert_eq!(enc.token_ids(texts[i]).unwrap(), ids, "{}", texts[i]);
        let want = floats(&s["embedding"]);
        let diff = max_abs_diff(&out[i * 384..(i + 1) * 384], &want);
        assert!(diff < 1e-4, "{}: {diff}", texts[i]);
    }
}

#[test]
fn minilm_behaves_like_language() {
    let mut enc = minilm();
    let words = [
        "cat", "kitten", "coffee", "sofa", "couch", "person", "chair",
    ];
    let mut e = vec![0.0; words.len() * 384];
    enc.encode(&words, &mut e).unwrap();
    let v = |w: &str| {
        let i = words.iter().position(|x| *x == w).unwrap();
        &e[i * 384..(i + 1) * 384]
    };
    let cos = |a: &str, b: &str| v(a).iter().zip(v(b)).map(|(x, y)| x * y).sum::<f32>();
    assert!(cos("cat", "kitten") > cos("cat", "coffee") + 0.3);
    assert!(cos("sofa", "couch") > cos("sofa", "chair") + 0.1);
    // The figures of an independent float64 implementation.
    assert!((cos("cat", "kitten") - 0.788).abs() < 2e-3);
    assert!((cos("cat", "coffee") - 0.429).abs() < 2e-3);
}

#[test]
fn mean_pooling_over_token_states_equals_the_pooled_graph() {
    let manifest = Manifest::builtin();
    let mut spec: TextSpec = manifest.text_encoder.clone().expect("MiniLM installed");
    spec.pooling = Pooling::Mean;
    spec.output = "tokens".into();
    let mut tokens = TextEncoder::open(&spec, &manifest).unwrap();
    let mut pooled = minilm();
    let texts = ["chair", "a photo of a rocket", "where is the chair?"];
    let (mut a, mut b) = (vec![0.0; 3 * 384], vec![0.0; 3 * 384]);
    tokens.encode(&texts, &mut a).unwrap();
    pooled.encode(&texts, &mut b).unwrap();
    assert!(max_abs_diff(&a, &b) < 1e-5);
    // Pooling claim and output shape disagree: a shape error at open.
    spec.pooling = Pooling::Graph;
    assert!(matches!(
        TextEncoder::open(&spec, &manifest),
        Err(ModelError::Shape { .. })
    ));
}

#[test]
fn missing_pieces_name_the_setup_command() {
    let err = runtime::find_library(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
    assert!(err.to_string().contains("scripts/setup.sh"), "{err}");
    let err = rvipe_models::DenseEmbedder::open(&dense_spec("absent.onnx"), &tiny_manifest())
        .unwrap_err();
    assert!(matches!(err, ModelError::MissingFile { .. }));
    assert!(err.to_string().contains("scripts/setup.sh"));
    // The runtime the tests use is the one setup installed.
    let lib = runtime::find_library(None).unwrap();
    assert!(
        lib.to_string_lossy().contains("libonnxruntime.so.1.31"),
        "{}",
        lib.display()
    );
}

#[test]
fn an_empty_manifest_falls_back_and_says_so() {
    let m = Models::open(&Manifest::default()).unwrap();
    assert!(m.embeddings.is_none() && m.depth.is_none() && m.adaptor.is_none());
    assert_eq!(m.text.as_ref().map(TextEncoder::dim), Some(384));
    assert_eq!(m.notes.len(), 6);
    assert!(m.notes[0].contains("built-in descriptor"));
    assert!(m.notes.iter().any(|n| n.contains("no depth prior")));
}

#[test]
fn a_manifest_file_opens_every_role() {
    let tiny = models_dir().join("tiny");
    let minilm = models_dir().join("minilm");
    let dir = std::env::temp_dir().join(format!("rvipe-manifest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = format!(
        r#"
[runtime]
threads = 1

[embeddings]
file = "{t}/embed.onnx"
input_size = [64, 48]
mean = [0.5, 0.5, 0.5]
std = [0.25, 0.25, 0.25]

[language_adaptor]
file = "{t}/adaptor.onnx"

[text_encoder]
file = "{m}/text_encoder.onnx"
tokenizer = "{m}/tokenizer.json"
output = "embedding"

[depth]
file = "{t}/depth.onnx"
input_size = [64, 48]
kind = "inverse"

[flow]
file = "{t}/flow.onnx"
input_size = [64, 48]

[intrinsics]
file = "{t}/intrinsics.onnx"
input_size = [64, 48]
kind = "normalised"
"#,
        t = tiny.display(),
        m = minilm.display()
    );
    let path = dir.join("models.toml");
    std::fs::write(&path, text).unwrap();
    let manifest = Manifest::load(&path).unwrap();
    let mut m = Models::open(&manifest).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(m.embeddings.as_ref().unwrap().dim(), 16);
    assert_eq!(m.adaptor.as_ref().unwrap().out_dim(), 8);
    assert_eq!(m.text.as_ref().unwrap().dim(), 384);
    assert_eq!(m.depth.as_ref().unwrap().kind(), DepthKind::Inverse);
    assert!(m.flow.is_some() && m.intrinsics.is_some());
    assert!(m.notes.iter().any(|n| n.contains("flow.onnx")));
    // The opened embedder works at another frame size.
    let mut out = vec![0.0; 16 * 12 * 16];
    m.embeddings
        .as_mut()
        .unwrap()
        .embed(&test_image(128, 96), 128, 96, &mut out)
        .unwrap();
    // A manifest naming a file that is not there fails at open, naming it.
    let bad = Manifest::parse(
        "[depth]\nfile = \"nope.onnx\"\ninput_size = [8, 8]\nkind = \"metric\"\n",
        &dir,
    )
    .unwrap();
    let err = Models::open(&bad).unwrap_err();
    assert!(err.to_string().contains("nope.onnx"), "{err}");
}

#[test]
fn flow_gives_grid_targets_from_the_model_flow() {
    let r = reference("tiny/reference.json");
    let spec = FlowSpec {
        file: "flow.onnx".into(),
        input_size: [64, 48],
        mean: [0.5; 3],
        std: [0.25; 3],
        output: String::new(),
        confidence: String::new(),
    };
    let mut f = FlowModel::open(&spec, &tiny_manifest()).unwrap();
    let a = test_image(64, 48);
    let b: Vec<u8> = a.iter().map(|v| 255 - v).collect();
    // A frame twice the model's size: flow in model pixels doubles in frame pixels.
    let up = |img: &[u8]| -> Vec<u8> {
        let mut out = vec![0u8; 128 * 96 * 3];
        for y in 0..96 {
            for x in 0..128 {
                for c in 0..3 {
                    out[(y * 128 + x) * 3 + c] = img[((y / 2) * 64 + x / 2) * 3 + c];
                }
            }
        }
        out
    };
    let (mut t, mut w) = (vec![[0.0; 2]; 16 * 12], vec![[0.0; 2]; 16 * 12]);
    f.flow(&up(&a), &up(&b), 128, 96, &mut t, &mut w).unwrap();
    assert!(w.iter().all(|w| *w == [1.0, 1.0]));
    // At the model's own size, against numpy: a cell centre (8x + 3.5, 8y + 3.5) samples
    // the four model pixels around it; grid targets move by flow / 8.
    let (mut t1, mut w1) = (vec![[0.0; 2]; 8 * 6], vec![[0.0; 2]; 8 * 6]);
    f.flow(&a, &b, 64, 48, &mut t1, &mut w1).unwrap();
    let flow = floats(&r["flow"]["flow"]);
    for (u, t) in t1.iter().enumerate() {
        let (x, y) = (u % 8, u / 8);
        let at = |c: usize| {
            [(3, 3), (4, 3), (3, 4), (4, 4)]
                .iter()
                .map(|(dx, dy)| flow[c * 64 * 48 + (8 * y + dy) * 64 + 8 * x + dx])
                .sum::<f32>()
                / 4.0
        };
        assert!((t[0] - (x as f32 + at(0) / 8.0)).abs() < 1e-4, "cell {u}");
        assert!((t[1] - (y as f32 + at(1) / 8.0)).abs() < 1e-4, "cell {u}");
    }
    // Twice the frame size: finite, and the model's y flow is half its x flow.
    for (u, t) in t.iter().enumerate() {
        let (dx, dy) = (t[0] - (u % 16) as f32, t[1] - (u / 16) as f32);
        assert!(dx.is_finite() && (dy - 0.5 * dx).abs() < 1e-4);
    }
    assert!(f.flow(&a, &b, 64, 48, &mut t, &mut w).is_err());
}

#[test]
fn intrinsics_come_out_in_frame_pixels() {
    let r = reference("tiny/reference.json");
    let k = floats(&r["intrinsics"]["normalised"]);
    let spec = IntrinsicsSpec {
        file: "intrinsics.onnx".into(),
        input_size: [64, 48],
        mean: [0.5; 3],
        std: [0.25; 3],
        kind: IntrinsicsKind::Normalised,
        output: String::new(),
    };
    let mut m = IntrinsicsModel::open(&spec, &tiny_manifest()).unwrap();
    let est = m.estimate(&test_image(128, 96), 128, 96).unwrap();
    let want = [k[0] * 128.0, k[1] * 96.0, k[2] * 128.0, k[3] * 96.0];
    for (a, b) in est.iter().zip(want) {
        assert!((*a as f32 - b).abs() < 1e-3, "{est:?} vs {want:?}");
    }
    // The same model read as a field of view is a shape error, not a wrong camera.
    let vfov = IntrinsicsSpec {
        kind: IntrinsicsKind::VfovDeg,
        ..spec
    };
    assert!(matches!(
        IntrinsicsModel::open(&vfov, &tiny_manifest()),
        Err(ModelError::Shape { .. })
    ));
}
