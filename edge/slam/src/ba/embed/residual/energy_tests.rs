//! The embedding term's energy, cell Gram tables, kept products and models against
//! direct evaluation and finite differences.

use super::*;

/// `pixels` target embeddings and one source embedding of `dim` values, positive on
/// average, from a linear congruential generator seeded with `seed`.
fn random_embeddings(pixels: usize, dim: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut state = seed;
    let mut rand = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32
    };
    let z_j = (0..pixels * dim).map(|_| rand() + 0.3).collect();
    let z_i = (0..dim).map(|_| rand() + 0.3).collect();
    (z_j, z_i)
}

/// `data` as a `w × h` grid of `dim` values per pixel, without cell Gram matrices.
fn plain_grid(data: &[f32], dim: usize, w: usize, h: usize) -> EmbeddingGrid<'_> {
    EmbeddingGrid {
        data,
        dim,
        width: w,
        height: h,
        grams: CellGrams::NONE,
    }
}

/// `plain` with its cells' Gram matrices over `k` components, built into `cells`.
fn table_grid<'a>(
    plain: EmbeddingGrid<'a>,
    k: usize,
    cells: &'a mut Vec<CellGram>,
) -> EmbeddingGrid<'a> {
    plain.cell_grams(k, cells);
    EmbeddingGrid {
        grams: CellGrams { k, cells },
        ..plain
    }
}

#[test]
fn the_model_is_the_linearisation_at_its_point_and_first_order_near_it() {
    let (w, h, dim) = (4, 3, 16);
    let (z_j, z_i) = random_embeddings(w * h, dim, 777);
    let grid = plain_grid(&z_j, dim, w, h);
    let at = [1.4, 0.6];
    let exact = grid.linearize(&z_i, at, dim, 2.0).expect("inside");
    let model = EmbeddingModel::new(at, &exact);
    let same = model.within(at, 0.1, 2.0).expect("at its point");
    assert!((same.residual_sq - exact.residual_sq).abs() < 1e-6);
    assert!((same.cosine - exact.cosine).abs() < 1e-6);
    for (a, b) in same.gradient.iter().zip(&exact.gradient) {
        assert!((a - b).abs() < 1e-6);
    }
    // Off its point the model's residual misses the exact one by second order: the
    // miss shrinks ~4× when a small step halves (1.1e-4 at 0.05, 3.2e-5 at 0.025 here).
    let miss = |step: f64| {
        let mu = [at[0] + step, at[1] - 0.5 * step];
        let m = model.within(mu, 1.0, 2.0).expect("within");
        let e = grid.linearize(&z_i, mu, dim, 2.0).expect("inside");
        (m.residual_sq - e.residual_sq).abs()
    };
    let (wide, narrow) = (miss(0.05), miss(0.025));
    assert!(wide > 1e-7 && narrow < 0.4 * wide, "{wide} then {narrow}");
    assert!(model.within([at[0] + 0.2, at[1]], 0.1, 2.0).is_none());
    assert!(model.within(at, 0.0, 2.0).is_none());
    assert!(EmbeddingModel::NONE.within(at, 1.0, 2.0).is_none());
}

#[test]
fn the_cell_gram_table_gives_what_each_sample_builds() {
    let (w, h, dim, k) = (5, 4, 20, 13);
    let (z_j, z_i) = random_embeddings(w * h, dim, 4242);
    let plain = plain_grid(&z_j, dim, w, h);
    let mut cells = Vec::new();
    let table = table_grid(plain, k, &mut cells);
    for mu in [[0.0, 0.0], [1.3, 0.7], [3.9, 2.2], [4.0, 3.0], [2.5, 1.0]] {
        let a = plain.linearize(&z_i, mu, k, 2.0).expect("inside");
        let b = table.linearize(&z_i, mu, k, 2.0).expect("inside");
        assert_eq!(a, b, "μ {mu:?}");
        // The energy's cosine is the linearisation's, exactly, with the table; the
        // three-product form without it agrees to f32 rounding.
        assert_eq!(table.cosine(&z_i, mu, k), Some(b.cosine));
        let direct = plain.cosine(&z_i, mu, k).expect("inside");
        assert!((direct - b.cosine).abs() < 1e-6, "{direct} vs {}", b.cosine);
        // Built for 13 components: a linearisation over 9 builds its own.
        let c = table.linearize(&z_i, mu, 9, 2.0).expect("inside");
        assert_eq!(c, plain.linearize(&z_i, mu, 9, 2.0).expect("inside"));
    }
    assert!(table.linearize(&z_i, [4.1, 1.0], k, 2.0).is_none());
}

#[test]
fn kept_cell_products_give_the_same_numbers_within_their_cell() {
    // k = 13: the products' remainder past the eight-lane chunks is kept too.
    let (w, h, dim, k) = (5, 4, 20, 13);
    let (z_j, z_i) = random_embeddings(w * h, dim, 777);
    let mut cells = Vec::new();
    let plain = plain_grid(&z_j, dim, w, h);
    let grid = table_grid(plain, k, &mut cells);
    let mut dots = CellDots::NONE;
    // Within cell (1, 0), then into (2, 0), back into (1, 0), and off the grid.
    let path = [
        ([1.3, 0.7], false),
        ([1.9, 0.2], true),
        ([1.0, 0.0], true),
        ([2.1, 0.7], false),
        ([2.6, 0.9], true),
        ([1.5, 0.5], false),
    ];
    for (mu, kept) in path {
        let fresh = grid.linearize(&z_i, mu, k, 2.0).expect("inside");
        let (lin, was_kept) = grid
            .linearize_cached(&z_i, mu, k, 2.0, &mut dots)
            .expect("inside");
        assert_eq!(lin, fresh, "μ {mu:?}");
        assert_eq!(was_kept, kept, "μ {mu:?}");
        assert_eq!(grid.cosine_cached(&z_i, mu, k, &dots), Some(fresh.cosine));
    }
    assert!(
        grid.linearize_cached(&z_i, [4.5, 1.0], k, 2.0, &mut dots)
            .is_none()
    );
    // Another cell's products are not used for the cosine.
    let mu = [3.2, 2.4];
    assert_eq!(
        grid.cosine_cached(&z_i, mu, k, &dots),
        grid.cosine(&z_i, mu, k)
    );
}

#[test]
fn gradient_is_half_the_derivative_of_the_squared_residual() {
    let (w, h, dim) = (4, 3, 16);
    let (z_j, z_i) = random_embeddings(w * h, dim, 12345);
    for mu in [[1.3, 0.7], [0.4, 1.6], [2.2, 1.1]] {
        let grid = plain_grid(&z_j, dim, w, h);
        let lin = grid.linearize(&z_i, mu, dim, 2.0).expect("inside");
        let e = |m: [f64; 2]| 8.0 * (1.0 - grid.cosine(&z_i, m, dim).expect("inside"));
        // Smooth inside a bilinear cell; a wide step keeps f32 rounding out of it.
        let step = 1e-2;
        for axis in 0..2 {
            let (mut p, mut m) = (mu, mu);
            p[axis] += step;
            m[axis] -= step;
            let numeric = (e(p) - e(m)) / (2.0 * step);
            assert!(
                (numeric - 2.0 * lin.gradient[axis]).abs() < 1e-3 * (1.0 + numeric.abs()),
                "μ {mu:?} axis {axis}: numeric {numeric}, 2g {}",
                2.0 * lin.gradient[axis]
            );
        }
    }
}

#[test]
fn lanes_give_each_pixel_what_it_gets_alone() {
    let (w, h, dim, k) = (5, 4, 24, 20);
    let (z_j, _) = random_embeddings(w * h, dim, 4242);
    let (mut z_src, _) = random_embeddings(6, dim, 99);
    // Source pixel 5 is zero: no term.
    z_src[5 * dim..].fill(0.0);
    let plain = plain_grid(&z_j, dim, w, h);
    let mut cells = Vec::new();
    let grid = table_grid(plain, k, &mut cells);
    let source = plain_grid(&z_src, dim, 6, 1);
    let mut dots = vec![CellDots::NONE; 6];
    let mut alone = dots.clone();
    let mut out = [None; LANES];
    let batches: [&[(usize, [f64; 2])]; 3] = [
        &[
            (0, [1.3, 0.7]),
            (1, [3.9, 2.2]),
            (2, [5.5, 1.0]),
            (3, [0.0, 3.0]),
        ],
        &[(4, [2.5, 2.5]), (5, [1.1, 1.1]), (0, [2.6, 0.2])],
        &[(1, [3.2, 2.8])],
    ];
    for lanes in batches.iter().chain(&batches) {
        grid.linearize_lanes(&source, lanes, k, 2.0, &mut dots, &mut out);
        for (&(u, mu), got) in lanes.iter().zip(&out) {
            let z = &z_src[u * dim..(u + 1) * dim];
            let want = grid.linearize_cached(z, mu, k, 2.0, &mut alone[u]);
            assert_eq!(*got, want, "pixel {u} at {mu:?}");
            if u == 5 || mu[0] > 4.0 {
                assert!(got.is_none(), "pixel {u} at {mu:?}");
            }
        }
    }
    assert_eq!(dots, alone);
    // The second pass kept the products of every pixel whose sample stayed in its cell.
    grid.linearize_lanes(&source, batches[0], k, 2.0, &mut dots, &mut out);
    assert!(
        out[0].is_some_and(|(_, kept)| !kept),
        "pixel 0 moved to another cell since"
    );
    assert!(out[1].is_some_and(|(_, kept)| kept));
}
