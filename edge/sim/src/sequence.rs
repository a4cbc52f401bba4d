//! A simulated sequence written in the TUM RGB-D layout: `rgb/`, `depth/` (16-bit PNG,
//! depth × 5000), `labels/` (8-bit class ids), `instances/` (16-bit instance ids),
//! `rgb.txt`, `depth.txt`, `labels.txt`, `groundtruth.txt` (`timestamp tx ty tz qx qy qz
//! qw`, camera-to-world), `classes.json`, and `intrinsics_gt.json` (the true
//! intrinsics, for evaluation only).

use crate::render::Image;
use crate::scene::CLASSES;
use crate::{Simulator, World, format_timestamp_us};
use rvipe_formats::FileError;
use rvipe_formats::tum::{encode_depth, format_pose_line, write_png};
use rvipe_formats::write_atomic;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Writes frames `0..frames` of `sim` into `root` in the TUM layout. `on_frame` is
/// called after each frame (progress reporting).
pub fn write_sequence(
    root: &Path,
    sim: &mut Simulator,
    frames: usize,
    mut on_frame: impl FnMut(usize),
) -> Result<(), FileError> {
    for sub in ["rgb", "depth", "labels", "instances"] {
        let p = root.join(sub);
        fs::create_dir_all(&p).map_err(|source| FileError::Io {
            path: p.clone(),
            source,
        })?;
    }
    let cfg = *sim.config();
    let header = |what: &str| {
        format!(
            "# {what}\n# simulated sequence '{}' seed {} ({}x{})\n# timestamp filename\n",
            cfg.scene, cfg.seed, cfg.width, cfg.height
        )
    };
    let (mut rgb_txt, mut depth_txt, mut labels_txt) = (
        header("color images"),
        header("depth maps"),
        header("class labels"),
    );
    let mut gt_txt = format!(
        "# ground truth trajectory\n# simulated sequence '{}' seed {}\n# timestamp tx ty tz qx qy qz qw\n",
        cfg.scene, cfg.seed
    );
    let mut image = Image::new(cfg.width, cfg.height);
    let mut depth16 = vec![0u8; 2 * cfg.width * cfg.height];
    let mut inst16 = vec![0u8; 2 * cfg.width * cfg.height];
    let (w, h) = (cfg.width, cfg.height);
    for k in 0..frames {
        let pose = sim.render(k, &mut image);
        let ts = format_timestamp_us(sim.timestamp_us(k));
        for (dst, &d) in depth16.chunks_exact_mut(2).zip(&image.depth_m) {
            dst.copy_from_slice(&encode_depth(d).to_be_bytes());
        }
        for (dst, &i) in inst16.chunks_exact_mut(2).zip(&image.instance_id) {
            dst.copy_from_slice(&i.to_be_bytes());
        }
        use png::{BitDepth as B, ColorType as C};
        let name = format!("{ts}.png");
        write_png(
            &root.join("rgb").join(&name),
            w,
            h,
            C::Rgb,
            B::Eight,
            &image.rgb,
        )?;
        write_png(
            &root.join("depth").join(&name),
            w,
            h,
            C::Grayscale,
            B::Sixteen,
            &depth16,
        )?;
        write_png(
            &root.join("labels").join(&name),
            w,
            h,
            C::Grayscale,
            B::Eight,
            &image.class_id,
        )?;
        write_png(
            &root.join("instances").join(&name),
            w,
            h,
            C::Grayscale,
            B::Sixteen,
            &inst16,
        )?;
        let _ = writeln!(rgb_txt, "{ts} rgb/{name}");
        let _ = writeln!(depth_txt, "{ts} depth/{name}");
        let _ = writeln!(labels_txt, "{ts} labels/{name}");
        format_pose_line(&mut gt_txt, &ts, &pose);
        on_frame(k);
    }
    let k = sim.intrinsics();
    let classes = serde_json::json!({
        "simulated": true,
        "scene": cfg.scene.as_str(),
        "classes": CLASSES.iter().map(|c| serde_json::json!({
            "id": c.id, "name": c.name, "background": c.background,
        })).collect::<Vec<_>>(),
        "displaced_instance": if cfg.scene.has_displaced_object() { Some(World::DISPLACED_INSTANCE) } else { None },
        "label_images": "labels/: 8-bit class id; instances/: 16-bit instance id",
    });
    let intrinsics = serde_json::json!({
        "note": "true intrinsics of the simulated camera: for evaluation only, never an input",
        "width": cfg.width, "height": cfg.height,
        "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
    });
    let files: [(&str, String); 6] = [
        ("rgb.txt", rgb_txt),
        ("depth.txt", depth_txt),
        ("labels.txt", labels_txt),
        ("groundtruth.txt", gt_txt),
        ("classes.json", format!("{classes:#}\n")),
        ("intrinsics_gt.json", format!("{intrinsics:#}\n")),
    ];
    for (name, text) in files {
        write_atomic(&root.join(name), text.as_bytes())?;
    }
    Ok(())
}
