//! One source keyframe's part of the Schur complement: its disparities eliminated from
//! the linearisation `linearize_keyframe` summed into its scratch, and after the
//! camera step the back-substitution that gives their own step; and the scratch of the
//! reduced system's Cholesky solve.

use super::pixels::{DIAGONAL_FLOOR, KeyframeLin};
use faer::dyn_stack::{MemBuffer, StackReq};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef};

/// Keyframe `i`'s part of the Schur complement: with `C` its coupling rows and
/// `D = diag(inv)` the damped inverse disparity block, the relative block `Cᵀ D C` and
/// right-hand side `Cᵀ D g_d` (two matrix products), then mapped to the local layout.
pub(super) fn schur_keyframe(kl: &mut KeyframeLin, lambda: f64) {
    let nr = kl.rel_len;
    if kl.frozen {
        // Held disparities: nothing to eliminate (and `inv` 0 keeps their step 0).
        kl.inv.fill(0.0);
        kl.schur.fill(0.0);
        kl.schur_rhs.fill(0.0);
        return;
    }
    for (inv, &hdd) in kl.inv.iter_mut().zip(&kl.hdd) {
        *inv = if hdd > 0.0 {
            1.0 / (hdd * (1.0 + lambda) + DIAGONAL_FLOOR)
        } else {
            0.0
        };
    }
    if kl.active.is_empty() || nr == 0 {
        return;
    }
    let rows = kl
        .coupling
        .chunks_exact(nr)
        .zip(kl.weighted.chunks_exact_mut(nr));
    for ((row, weighted), &inv) in rows.zip(&kl.inv) {
        for (w, c) in weighted.iter_mut().zip(row) {
            *w = inv * c;
        }
    }
    let n = kl.hdd.len();
    let coupling = MatRef::from_row_major_slice(&kl.coupling, n, nr);
    let weighted = MatRef::from_row_major_slice(&kl.weighted, n, nr);
    let gd = MatRef::from_column_major_slice(&kl.gd, n, 1);
    let par = faer::Par::Seq;
    matmul(
        MatMut::from_row_major_slice_mut(&mut kl.schur_rel, nr, nr),
        Accum::Replace,
        weighted.transpose(),
        coupling,
        1.0,
        par,
    );
    matmul(
        MatMut::from_column_major_slice_mut(&mut kl.schur_rhs_rel, nr, 1),
        Accum::Replace,
        weighted.transpose(),
        gd,
        1.0,
        par,
    );
    // Local block B·S·Bᵀ and right-hand side B·r from the relative ones.
    let l = kl.schur_rhs.len();
    for a in 0..l {
        let b_row = &kl.basis[a * nr..(a + 1) * nr];
        kl.schur_rhs[a] = dot(b_row, &kl.schur_rhs_rel);
        for q in 0..nr {
            let mut v = 0.0;
            for (p, b) in b_row.iter().enumerate() {
                v += b * kl.schur_rel[p * nr + q];
            }
            kl.schur_half[a * nr + q] = v;
        }
    }
    for a in 0..l {
        let half = &kl.schur_half[a * nr..(a + 1) * nr];
        for b in a..l {
            let v = dot(half, &kl.basis[b * nr..(b + 1) * nr]);
            kl.schur[a * l + b] = v;
            kl.schur[b * l + a] = v;
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

pub(super) fn back_substitute(kl: &mut KeyframeLin, delta_c: &[f64]) {
    kl.local_step.fill(0.0);
    for &(p, slot) in &kl.active {
        kl.local_step[p] = delta_c[slot];
    }
    // The relative step Bᵀ·δ: per edge ξ_j + M·ξ_i, then K.
    let nr = kl.rel_len;
    for q in 0..nr {
        kl.rel_step[q] = (0..kl.local_step.len())
            .map(|a| kl.basis[a * nr + q] * kl.local_step[a])
            .sum();
    }
    let n = kl.hdd.len();
    if nr > 0 {
        // δd = D (g_d − C · step), with `C · step` formed in `delta_d` first.
        matmul(
            MatMut::from_column_major_slice_mut(&mut kl.delta_d, n, 1),
            Accum::Replace,
            MatRef::from_row_major_slice(&kl.coupling, n, nr),
            MatRef::from_column_major_slice(&kl.rel_step, nr, 1),
            1.0,
            faer::Par::Seq,
        );
    } else {
        kl.delta_d.fill(0.0);
    }
    for ((dd, &inv), &gd) in kl.delta_d.iter_mut().zip(&kl.inv).zip(&kl.gd) {
        *dd = if inv == 0.0 { 0.0 } else { inv * (gd - *dd) };
    }
}

/// A faer scratch buffer that remembers its size (so the adjuster can be cloned).
pub(super) struct Scratch {
    request: StackReq,
    pub(super) buffer: MemBuffer,
}

impl Scratch {
    pub(super) fn new(request: StackReq) -> Self {
        Self {
            request,
            buffer: MemBuffer::new(request),
        }
    }
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Self::new(self.request)
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Scratch({:?})", self.request)
    }
}
