//! The SIMULATED embeddings built from the real MiniLM embeddings of the class names:
//! language queries through the same MiniLM find what they name in rendered frames
//! ("couch" → sofa, "kitten" → the cat photo, "person" → the people).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_models::TextEncoder;
use rvipe_sim::oracle::SimulatedEmbeddings;
use rvipe_sim::{CLASSES, Image, SceneName, SimConfig, Simulator};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

struct Cells {
    /// Unit embeddings, `dim` per cell.
    z: Vec<f32>,
    /// Majority class per cell.
    class: Vec<u8>,
}

/// Cells of a few frames that together show every object class.
fn cells(enc: &mut TextEncoder) -> Cells {
    let mut oracle = SimulatedEmbeddings::from_class_names(enc.dim(), 5, |names, out| {
        enc.encode(names, out).map_err(BoxError::from)
    })
    .unwrap();
    let dim = oracle.dim();
    let (w, h) = (320, 240);
    let (gw, gh) = (w / 8, h / 8);
    let mut all = Cells {
        z: Vec::new(),
        class: Vec::new(),
    };
    let views = [
        (SceneName::StaticXyz, 0),
        (SceneName::WalkingHalfsphere, 0),
        (SceneName::WalkingXyz, 60),
        (SceneName::WalkingXyz, 200),
    ];
    for (scene, frame) in views {
        let mut sim = Simulator::new(SimConfig {
            frames: 300,
            width: w,
            height: h,
            ..SimConfig::new(scene)
        })
        .unwrap();
        let mut img = Image::new(w, h);
        sim.render(frame, &mut img);
        let mut z = vec![0.0; dim * gw * gh];
        oracle.embed(&img, frame as u64, &mut z).unwrap();
        for c in 0..gw * gh {
            let (cx, cy) = (c % gw, c / gw);
            let mut hist = [0u32; CLASSES.len()];
            for k in 0..64 {
                hist[img.class_id[(cy * 8 + k / 8) * w + cx * 8 + k % 8] as usize] += 1;
            }
            let (best, count) = hist.iter().enumerate().max_by_key(|(_, n)| **n).unwrap();
            if *count < 48 {
                continue; // boundary cells mix classes
            }
            all.class.push(best as u8);
            // Channel-major → this cell's vector.
            all.z.extend((0..dim).map(|k| z[k * gw * gh + c]));
        }
    }
    all
}

#[test]
fn queries_through_minilm_find_the_named_class() {
    let mut enc = TextEncoder::minilm().expect("MiniLM: bash scripts/setup.sh --deps");
    let dim = enc.dim();
    let cells = cells(&mut enc);
    let id = |name: &str| CLASSES.iter().find(|c| c.name == name).unwrap().id;
    let queries = [
        ("couch", "sofa"),
        ("person", "person"),
        ("kitten", "cat"),
        ("astronaut", "astronaut"),
        ("a cup of coffee", "coffee"),
        ("chair", "chair"),
        ("bookcase", "bookshelf"),
        ("potted plant", "plant"),
        ("computer screen", "monitor"),
    ];
    for (query, want) in queries {
        let mut q = vec![0.0; dim];
        enc.encode(&[query], &mut q).unwrap();
        let scores: Vec<f32> = cells
            .z
            .chunks(dim)
            .map(|z| z.iter().zip(&q).map(|(a, b)| a * b).sum())
            .collect();
        // The class whose cells score highest on average.
        let mut sums = [(0.0f32, 0u32); CLASSES.len()];
        for (s, &c) in scores.iter().zip(&cells.class) {
            sums[c as usize].0 += s;
            sums[c as usize].1 += 1;
        }
        assert!(
            sums[id(want) as usize].1 >= 10,
            "{want}: too few cells in view"
        );
        let best = (0..CLASSES.len())
            .filter(|&c| sums[c].1 >= 10)
            .max_by(|&a, &b| {
                let (ma, mb) = (sums[a].0 / sums[a].1 as f32, sums[b].0 / sums[b].1 as f32);
                ma.total_cmp(&mb)
            })
            .unwrap();
        assert_eq!(CLASSES[best].name, want, "query {query:?}");
        // The 20 best cells are mostly of that class.
        let mut order: Vec<usize> = (0..scores.len()).collect();
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
        let hits = order[..20]
            .iter()
            .filter(|&&i| cells.class[i] == id(want))
            .count();
        assert!(
            hits >= 16,
            "query {query:?}: {hits}/20 of the top cells are {want}"
        );
    }
}
