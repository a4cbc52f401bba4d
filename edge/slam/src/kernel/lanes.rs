//! The IRLS weights of eight residuals at once ([`Kernel::weights`]). ARK's shape
//! changes from pixel to pixel, so one at a time its weight is a chain of unpredictable
//! branches and a power; in `f32x8` lanes it is branch-free: every lane takes the
//! general form (which is the closed form at `α = 0` and `α = −2`), `α = 2` is selected.

use super::{ArkConfig, Kernel};
use wide::f32x8;

/// Residuals per call of [`Kernel::weights`].
pub const WEIGHT_LANES: usize = 8;

impl Kernel {
    /// [`Self::weight`] of eight residual magnitudes `r` at stabilities `s`, rounded to
    /// f32 (as BA stores them). ARK's (with `α_dyn ≥ −16` and `θ_s > θ_m > 0`) are
    /// computed in f32 lanes: within a few f32 rounding steps of [`Self::weight`]
    /// (relative `1e-5`); the others are [`Self::weight`]'s.
    pub fn weights(&self, r: &[f64; WEIGHT_LANES], s: &[f64; WEIGHT_LANES]) -> [f32; WEIGHT_LANES] {
        match self {
            Kernel::Ark(cfg)
                if cfg.alpha_dyn >= -16.0 && cfg.theta_s > cfg.theta_m && cfg.theta_m > 0.0 =>
            {
                ark_lanes(cfg, r, s)
            }
            _ => std::array::from_fn(|l| self.weight(r[l], s[l]) as f32),
        }
    }
}

/// ARK's weights in f32 lanes: [`ArkConfig::alpha`] and [`super::barron_weight`].
#[inline(always)]
fn ark_lanes(
    cfg: &ArkConfig,
    r: &[f64; WEIGHT_LANES],
    s: &[f64; WEIGHT_LANES],
) -> [f32; WEIGHT_LANES] {
    let splat = f32x8::splat;
    let lanes = |x: &[f64; WEIGHT_LANES]| f32x8::new(x.map(|x| x as f32));
    let (one, two) = (splat(1.0), splat(2.0));
    let r = lanes(r).abs();
    let s = lanes(s).fast_clamp(splat(0.0), one);
    let (theta_s, theta_m) = (splat(cfg.theta_s as f32), splat(cfg.theta_m as f32));
    let alpha_dyn = cfg.alpha_dyn as f32;
    let between = one + (s - theta_m) / (theta_s - theta_m);
    let below = splat(alpha_dyn) + s / theta_m * splat(1.0 - alpha_dyn);
    let alpha = s
        .simd_ge(theta_s)
        .select(two, s.simd_ge(theta_m).select(between, below));
    let c2 = splat((cfg.scale_px * cfg.scale_px) as f32);
    let z = r * r / c2;
    // `α = 2` gives `b = 0` here (an infinite or NaN base): selected away below.
    let b = (alpha - two).abs();
    let power = (z / b + one).powf_simd(splat(0.5) * alpha - one);
    let w = alpha.simd_ge(two).select(one, power) / c2;
    // Below ε the weight is `ρ'(r)/ε = w · r/ε`.
    let epsilon = splat(cfg.epsilon as f32);
    r.simd_ge(epsilon).select(w, w * r / epsilon).to_array()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn ark_lanes_are_the_scalar_weights(
            r in proptest::array::uniform8(prop_oneof![0.0..1e-6f64, 0.0..3.0f64, 3.0..300.0f64]),
            s in proptest::array::uniform8(prop_oneof![0.0..1.0f64, Just(0.35), Just(0.75), -0.5..1.5f64]),
            alpha_dyn in prop_oneof![Just(-2.0), Just(0.0), -16.0..0.0f64],
            scale in 0.3..3.0f64,
        ) {
            let kernel = Kernel::Ark(ArkConfig { alpha_dyn, scale_px: scale, ..ArkConfig::default() });
            let lanes = kernel.weights(&r, &s);
            for l in 0..WEIGHT_LANES {
                let w = kernel.weight(r[l], s[l]);
                let got = f64::from(lanes[l]);
                prop_assert!((got - w).abs() <= 1e-5 * w.abs() + 1e-30, "r {} s {}: {got} vs {w}", r[l], s[l]);
            }
        }
    }

    #[test]
    fn other_kernels_are_their_scalar_weights_rounded() {
        let r = [0.0, 1e-7, 0.3, 0.9, 1.0, 2.5, 40.0, 1e3];
        let s = [0.5; WEIGHT_LANES];
        for kernel in
            ["off", "l2:2", "huber:0.5", "cauchy", "gm"].map(|n| Kernel::parse(n).expect("kernel"))
        {
            let lanes = kernel.weights(&r, &s);
            for l in 0..WEIGHT_LANES {
                assert_eq!(lanes[l], kernel.weight(r[l], s[l]) as f32);
            }
        }
    }
}
