//! `rvipe-bench models`: per-model latency at the working resolution (640×480 frames,
//! one keyframe grid of 80×60 cells) and the PCA fit time on SIMULATED embeddings of 12
//! keyframes.
//!
//! Timed models: the real all-MiniLM-L6-v2 text encoder; the tiny random-weight test
//! models (their times are the adapter path's overhead — resize, normalise, run,
//! resample — not a real network's); and every model of `--manifest`.

use anyhow::{Result, anyhow};
use rvipe_models::{
    AdaptorSpec, DenseEmbedder, DenseLayout, DenseSpec, DepthKind, DepthModel, DepthSpec,
    LanguageAdaptor, Manifest, TextEncoder, runtime,
};
use rvipe_sim::oracle::{SimulatedEmbeddings, grid_size};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::pca::Pca;
use std::path::Path;
use std::time::Instant;

const W: usize = 640;
const H: usize = 480;

/// p50 and p99 of `runs` calls of `f` after two warm-up calls, milliseconds.
fn time(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<(f64, f64)> {
    f()?;
    f()?;
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        f()?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    Ok((at(0.5), at(0.99)))
}

fn row(role: &str, model: &str, what: &str, (p50, p99): (f64, f64)) -> serde_json::Value {
    println!("{role:<17} {model:<34} {what:<34} p50 {p50:>7.2} ms  p99 {p99:>7.2} ms");
    serde_json::json!({"role": role, "model": model, "input": what, "p50_ms": p50, "p99_ms": p99})
}

/// Times every model reachable: the built-in MiniLM, the tiny test models at the working
/// resolution, and those of `manifest`.
fn latencies(manifest: Option<&Path>, runs: usize) -> Result<Vec<serde_json::Value>> {
    let mut sim = Simulator::new(SimConfig::new(SceneName::WalkingXyz))?;
    let mut img = Image::new(W, H);
    sim.render(0, &mut img);
    let frame = img.rgb;
    let cells = (W / 8) * (H / 8);
    let mut rows = Vec::new();
    let text = |t: &mut TextEncoder, name: &str, rows: &mut Vec<serde_json::Value>| -> Result<()> {
        let mut one = vec![0.0; t.dim()];
        rows.push(row(
            "text_encoder",
            name,
            "1 sentence",
            time(runs, || Ok(t.encode(&["where is the chair?"], &mut one)?))?,
        ));
        let prompts: Vec<String> = (0..32)
            .map(|i| format!("a photo of object number {i}"))
            .collect();
        let prompts: Vec<&str> = prompts.iter().map(String::as_str).collect();
        let mut many = vec![0.0; 32 * t.dim()];
        rows.push(row(
            "text_encoder",
            name,
            "32 sentences",
            time(runs, || Ok(t.encode(&prompts, &mut many)?))?,
        ));
        Ok(())
    };
    let mut minilm = TextEncoder::minilm()?;
    text(&mut minilm, "all-MiniLM-L6-v2 (real)", &mut rows)?;

    let tiny = runtime::find_upwards(".models/tiny")
        .ok_or_else(|| anyhow!(".models/tiny missing: bash scripts/setup.sh --deps"))?;
    let tiny_manifest = Manifest {
        dir: tiny,
        ..Manifest::default()
    };
    let dense = DenseSpec {
        file: "embed.onnx".into(),
        input_size: [W, H],
        mean: [0.5; 3],
        std: [0.25; 3],
        layout: DenseLayout::Nchw,
        output: String::new(),
    };
    let mut e = DenseEmbedder::open(&dense, &tiny_manifest)?;
    let mut grid = vec![0.0; cells * e.dim()];
    rows.push(row(
        "embeddings",
        "tiny test model (16-d, stride 8)",
        "640x480 frame",
        time(runs, || Ok(e.embed(&frame, W, H, &mut grid)?))?,
    ));
    let adaptor = AdaptorSpec {
        file: "adaptor.onnx".into(),
        output: String::new(),
        batch: 4096,
    };
    let mut a = LanguageAdaptor::open(&adaptor, &tiny_manifest)?;
    let features = vec![0.1; cells * a.in_dim()];
    let mut projected = vec![0.0; cells * a.out_dim()];
    rows.push(row(
        "language_adaptor",
        "tiny test model (16 → 8)",
        "4800 cells",
        time(runs, || Ok(a.project(&features, &mut projected)?))?,
    ));
    let depth = DepthSpec {
        file: "depth.onnx".into(),
        input_size: [W, H],
        mean: [0.5; 3],
        std: [0.25; 3],
        kind: DepthKind::Metric,
        output: String::new(),
    };
    let mut d = DepthModel::open(&depth, &tiny_manifest)?;
    let mut depth_grid = vec![0.0; cells];
    rows.push(row(
        "depth",
        "tiny test model (3x3 conv)",
        "640x480 frame → grid",
        time(runs, || {
            Ok(d.predict(&frame, W, H, W / 8, H / 8, &mut depth_grid)?)
        })?,
    ));

    if let Some(path) = manifest {
        let m = Manifest::load(path)?;
        let mut models = rvipe_models::Models::open(&m)?;
        for note in &models.notes {
            println!("manifest: {note}");
        }
        let name = |p: &Path| p.display().to_string();
        if let (Some(e), Some(spec)) = (models.embeddings.as_mut(), m.embeddings.as_ref()) {
            let mut grid = vec![0.0; cells * e.dim()];
            rows.push(row(
                "embeddings",
                &name(&spec.file),
                "640x480 frame",
                time(runs, || Ok(e.embed(&frame, W, H, &mut grid)?))?,
            ));
        }
        if let (Some(a), Some(spec)) = (models.adaptor.as_mut(), m.language_adaptor.as_ref()) {
            let features = vec![0.1; cells * a.in_dim()];
            let mut out = vec![0.0; cells * a.out_dim()];
            rows.push(row(
                "language_adaptor",
                &name(&spec.file),
                "4800 cells",
                time(runs, || Ok(a.project(&features, &mut out)?))?,
            ));
        }
        if let (Some(t), Some(spec)) = (models.text.as_mut(), m.text_encoder.as_ref()) {
            text(t, &name(&spec.file), &mut rows)?;
        }
        if let (Some(d), Some(spec)) = (models.depth.as_mut(), m.depth.as_ref()) {
            let mut out = vec![0.0; cells];
            rows.push(row(
                "depth",
                &name(&spec.file),
                "640x480 frame → grid",
                time(runs, || {
                    Ok(d.predict(&frame, W, H, W / 8, H / 8, &mut out)?)
                })?,
            ));
        }
    }
    Ok(rows)
}

/// Model latencies, then PCA: fits `components` (capped at C) on 12 keyframes × 4800
/// cells for every C.
pub fn run(
    dims: &[usize],
    components: usize,
    max_samples: usize,
    manifest: Option<&Path>,
    runs: usize,
) -> Result<serde_json::Value> {
    let models = latencies(manifest, runs)?;
    let mut sim = Simulator::new(SimConfig::new(SceneName::WalkingXyz))?;
    let mut images = Vec::new();
    for k in 0..12 {
        let mut img = Image::new(640, 480);
        sim.render(k * 10, &mut img);
        images.push(img);
    }
    let (gw, gh) = grid_size(640, 480);
    let cells = gw * gh;
    let mut rows = Vec::new();
    for &c in dims {
        let mut oracle = SimulatedEmbeddings::random(c, 7);
        let mut samples = vec![0f32; images.len() * cells * c];
        let mut chw = vec![0f32; c * cells];
        for (f, img) in images.iter().enumerate() {
            oracle.embed(img, f as u64, &mut chw)?;
            for u in 0..cells {
                for k in 0..c {
                    samples[(f * cells + u) * c + k] = chw[k * cells + u];
                }
            }
        }
        let d = components.min(c);
        let t = Instant::now();
        let pca = Pca::fit(&samples, c, d, max_samples).map_err(|e| anyhow!("{e}"))?;
        let fit_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut z = vec![0f32; cells * d];
        let t = Instant::now();
        pca.compress_all(&samples[..cells * c], &mut z)
            .map_err(|e| anyhow!("{e}"))?;
        let compress_ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "pca C={c} D={d}: fit {fit_ms:.0} ms on {} of {} samples (one thread), explained {:.4}; compress one keyframe {compress_ms:.1} ms",
            pca.samples_used,
            samples.len() / c,
            pca.explained()
        );
        rows.push(serde_json::json!({
            "input_dim": c, "components": d, "samples": samples.len() / c, "samples_used": pca.samples_used,
            "fit_ms": fit_ms, "explained": pca.explained(), "compress_keyframe_ms": compress_ms,
        }));
    }
    Ok(
        serde_json::json!({"bench": "models", "embeddings": "SIMULATED", "pca": rows, "models": models}),
    )
}
