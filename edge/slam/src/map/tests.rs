//! Fusion, carving and persistence of the voxel map.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use super::*;
use crate::ba::Embeddings;
use rvipe_calib::Se3;

const W: usize = 8;
const H: usize = 6;

fn keyframe(pose: Se3, disparity: f64, stability: f64, feature: f32) -> RetiredKeyframe {
    RetiredKeyframe {
        timestamp_s: 1.0,
        world_from_camera: pose,
        grid_width: W,
        disparity: vec![disparity; W * H],
        colour: vec![[200, 100, 50]; W * H],
        features: Some(Embeddings {
            dim: 2,
            data: (0..W * H).flat_map(|_| [feature, 1.0]).collect(),
        }),
        stability: vec![stability; W * H],
        dynamic: None,
    }
}

fn k() -> Pinhole {
    Pinhole::new(4.0, 4.0, 3.5, 2.5)
}

#[test]
fn a_fronto_parallel_plane_lands_at_its_depth() {
    let mut map = VoxelMap::new(MapConfig::default(), 2);
    let fused = map
        .fuse(&keyframe(Se3::identity(), 0.5, 1.0, 0.0), &k())
        .unwrap();
    assert_eq!(fused, W * H);
    for v in map.voxels() {
        assert!((v.position[2] - 2.0).abs() < 1e-5);
        assert_eq!(v.key[2], 40);
        assert_eq!(v.colour, [200, 100, 50]);
        assert_eq!(v.keyframes, 1);
    }
    // Cell (0, 0) at x = (0 − 3.5) / 4 · 2 = −1.75.
    let corner = map.find([-35, -25, 40]).unwrap();
    assert!((map.voxel(corner).position[0] + 1.75).abs() < 1e-5);
    // Seen again from a camera 1 m back, in a map of 1 m voxels: the plane again,
    // voxels shared by both keyframes, features averaged over their points.
    let back = Se3::new(
        nalgebra::UnitQuaternion::identity(),
        nalgebra::Vector3::new(0.0, 0.0, -1.0),
    );
    let mut coarse = VoxelMap::new(
        MapConfig {
            voxel: 1.0,
            ..MapConfig::default()
        },
        2,
    );
    coarse
        .fuse(&keyframe(Se3::identity(), 0.5, 1.0, 0.0), &k())
        .unwrap();
    let first: Vec<u32> = coarse.voxels().map(|v| v.points).collect();
    coarse
        .fuse(&keyframe(back, 1.0 / 3.0, 1.0, 2.0), &k())
        .unwrap();
    assert!(coarse.voxels().all(|v| (v.position[2] - 2.0).abs() < 1e-5));
    let shared = (0..first.len())
        .find(|&v| coarse.voxel(v).keyframes == 2)
        .expect("a voxel seen from both cameras");
    let (p1, all) = (first[shared] as f32, coarse.voxel(shared).points as f32);
    let mut f = [0.0; 2];
    coarse.feature(shared, &mut f);
    assert!((f[0] - 2.0 * (all - p1) / all).abs() < 1e-6 && f[1] == 1.0);
    assert!(map.memory_bytes() > map.len() * 40);
}

#[test]
fn unstable_and_out_of_range_points_are_not_fused() {
    let mut map = VoxelMap::new(MapConfig::default(), 0);
    assert_eq!(
        map.fuse(&keyframe(Se3::identity(), 0.5, 0.2, 0.0), &k())
            .unwrap(),
        0
    );
    assert_eq!(map.skipped_unstable(), (W * H) as u64);
    assert_eq!(
        map.fuse(&keyframe(Se3::identity(), 0.01, 1.0, 0.0), &k())
            .unwrap(),
        0
    );
    let mut kf = keyframe(Se3::identity(), 0.5, 1.0, 0.0);
    kf.disparity[3] = f64::NAN;
    assert_eq!(map.fuse(&kf, &k()).unwrap(), W * H - 1);
    // A cell no edge weighed (NaN stability: its disparity was never estimated) is
    // left out and counted with the unstable ones.
    let skipped = map.skipped_unstable();
    kf.stability[5] = f64::NAN;
    assert_eq!(map.fuse(&kf, &k()).unwrap(), W * H - 2);
    assert_eq!(map.skipped_unstable(), skipped + 1);
    kf.colour.pop();
    assert!(matches!(
        map.fuse(&kf, &k()),
        Err(MapError::Keyframe { .. })
    ));
}

#[test]
fn save_and_load_round_trip_and_damage_is_an_error() {
    let mut map = VoxelMap::new(MapConfig::default(), 2);
    map.set_features("test features");
    map.fuse(&keyframe(Se3::identity(), 0.5, 0.9, 3.0), &k())
        .unwrap();
    map.set_pca(Some(
        Pca::from_parts(
            vec![0.5, 0.5, 0.0],
            vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            vec![2.0, 1.0],
            3.5,
            10,
        )
        .unwrap(),
    ));
    let bytes = map.encode();
    let back = VoxelMap::decode(&bytes).unwrap();
    assert_eq!(back.len(), map.len());
    assert_eq!(back.pca(), map.pca());
    assert_eq!(back.fused_keyframes(), 1);
    assert_eq!(back.features(), "test features");
    for v in 0..map.len() {
        assert_eq!(back.voxel(v), map.voxel(v));
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        map.feature(v, &mut a);
        back.feature(v, &mut b);
        assert_eq!(a, b);
    }
    assert!(VoxelMap::decode(&bytes[..bytes.len() - 3]).is_err());
    // One flipped byte anywhere in the middle is found by the checksum.
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    let e = VoxelMap::decode(&flipped).unwrap_err();
    assert!(e.contains("checksum"), "{e}");
    assert!(
        VoxelMap::decode(b"not a map at all")
            .unwrap_err()
            .contains("magic")
    );
    // PLY with scores.
    let text = map.ply(Some(&vec![0.25; map.len()]));
    assert!(text.contains(&format!("element vertex {}\n", map.len())));
    assert!(text.contains("property float score"));
    assert_eq!(text.lines().count(), 12 + map.len());
}

#[test]
fn free_space_carves_what_walked_away() {
    let mut map = VoxelMap::new(MapConfig::default(), 0);
    // Keyframe 1: the wall at 2 m, a "person" at 1 m over the middle cells.
    let mut with_person = keyframe(Se3::identity(), 0.5, 1.0, 0.0);
    for u in [19, 20, 27, 28] {
        with_person.disparity[u] = 1.0;
    }
    map.fuse(&with_person, &k()).unwrap();
    let person: Vec<usize> = (0..map.len())
        .filter(|&v| map.voxel(v).position[2] < 1.5)
        .collect();
    assert_eq!(person.len(), 4);
    // Another keyframe sees the wall through where the person stood.
    map.fuse(&keyframe(Se3::identity(), 0.5, 1.0, 0.0), &k())
        .unwrap();
    for v in 0..map.len() {
        let vx = map.voxel(v);
        assert_eq!(vx.is_transient(), person.contains(&v), "{vx:?}");
    }
    // A person who walks in later is carved by the keyframes that saw the wall
    // there before: a miss against one observation.
    let wall = || keyframe(Se3::identity(), 0.5, 1.0, 0.0);
    for history in [MapConfig::default().carve_history, 0] {
        let mut late = VoxelMap::new(
            MapConfig {
                carve_history: history,
                ..MapConfig::default()
            },
            0,
        );
        late.fuse(&wall(), &k()).unwrap();
        late.fuse(&with_person, &k()).unwrap();
        let transient = late.voxels().filter(|v| v.is_transient()).count();
        assert_eq!(transient, if history > 0 { 4 } else { 0 }, "{history}");
    }
    // Unstable cells carve nothing: they may be the transient themselves.
    let mut shaky = VoxelMap::new(MapConfig::default(), 0);
    shaky.fuse(&with_person, &k()).unwrap();
    for _ in 0..2 {
        shaky
            .fuse(&keyframe(Se3::identity(), 0.5, 0.1, 0.0), &k())
            .unwrap();
    }
    assert!(shaky.voxels().all(|v| !v.is_transient()));
}

/// Every voxel is found under its own key.
fn assert_indexed(map: &VoxelMap) {
    for v in 0..map.len() {
        assert_eq!(map.find(map.voxel(v).key), Some(v));
    }
}

#[test]
fn voxels_carved_away_leave_the_map() {
    let mut map = VoxelMap::new(MapConfig::default(), 2);
    let mut with_person = keyframe(Se3::identity(), 0.5, 1.0, 0.0);
    for u in [19, 20, 27, 28] {
        with_person.disparity[u] = 1.0;
    }
    map.fuse(&with_person, &k()).unwrap();
    let wall: Vec<Voxel> = map.voxels().filter(|v| v.position[2] > 1.5).collect();
    // One or two misses against one keyframe: transient, kept; the third drops them.
    for (walls, len) in [(1, 52), (2, 52), (3, 48)] {
        map.fuse(&keyframe(Se3::identity(), 0.5, 1.0, 0.0), &k())
            .unwrap();
        assert_eq!(map.len(), len, "after {walls} walls");
    }
    assert_eq!(map.dropped().carved, 4);
    assert_eq!(map.dropped().over_budget, 0);
    assert_indexed(&map);
    for before in &wall {
        let v = map.voxel(map.find(before.key).unwrap());
        assert_eq!(v.keyframes, 4);
        assert_eq!(v.position, before.position);
        let mut f = [0.0; 2];
        map.feature(map.find(before.key).unwrap(), &mut f);
        assert_eq!(f, [0.0, 1.0]);
    }
    // With `drop_misses = 0` nothing is dropped.
    let mut keep_all = VoxelMap::new(
        MapConfig {
            drop_misses: 0,
            ..MapConfig::default()
        },
        2,
    );
    keep_all.fuse(&with_person, &k()).unwrap();
    for _ in 0..5 {
        keep_all
            .fuse(&keyframe(Se3::identity(), 0.5, 1.0, 0.0), &k())
            .unwrap();
    }
    assert_eq!(keep_all.len(), 52);
}

#[test]
fn past_its_budget_the_map_keeps_the_best_supported_voxels() {
    // Facing +z and facing −z: two walls that cannot carve each other.
    let front = || keyframe(Se3::identity(), 0.5, 1.0, 1.0);
    let back = || {
        keyframe(
            Se3::new(
                nalgebra::UnitQuaternion::from_axis_angle(
                    &nalgebra::Vector3::y_axis(),
                    std::f64::consts::PI,
                ),
                nalgebra::Vector3::zeros(),
            ),
            0.5,
            1.0,
            -1.0,
        )
    };
    // Each wall is 48 voxels; 96 > 60 drops 42 (down to 90% of the budget).
    for (history, kept_front) in [(32, 48), (1, 6)] {
        let mut map = VoxelMap::new(
            MapConfig {
                max_voxels: 60,
                carve_history: history,
                ..MapConfig::default()
            },
            2,
        );
        for _ in 0..3 {
            map.fuse(&front(), &k()).unwrap();
        }
        map.fuse(&back(), &k()).unwrap();
        assert_eq!(map.len(), 54, "history {history}");
        assert_eq!(map.dropped().over_budget, 42);
        assert_indexed(&map);
        let fronts = map.voxels().filter(|v| v.position[2] > 0.0).count();
        // Seen by three keyframes, the front wall outranks the back one while both are
        // recent; once the front wall is older than the history, it goes first.
        assert_eq!(fronts, kept_front, "history {history}");
        for v in 0..map.len() {
            let mut f = [0.0; 2];
            map.feature(v, &mut f);
            let z = map.voxel(v).position[2];
            assert_eq!(f[0], z.signum(), "features moved with their voxels");
        }
        // At its budget (and with its carving history full) the map no longer grows in
        // memory.
        let mut bytes = 0;
        for round in 0..history + 3 {
            if round == history {
                bytes = map.memory_bytes();
            }
            map.fuse(&front(), &k()).unwrap();
            map.fuse(&back(), &k()).unwrap();
            assert!(map.len() <= 60);
        }
        assert_eq!(map.memory_bytes(), bytes, "history {history}");
    }
}
