//! Robust kernels: Barron's general loss with its exact special cases, the IRLS weights
//! derived from it, the temporal stability field and the three-regime shape map of the
//! adaptive robust kernel (ARK, paper Sec. III-E).

/// Barron's general robust loss `ρ_α(x, c)`:
///
/// `ρ = |α−2|/α · (((x/c)²/|α−2| + 1)^{α/2} − 1)`, with the limits
/// `α = 2`: `½(x/c)²`; `α = 0`: `log(½(x/c)² + 1)`; `α → −∞`: `1 − exp(−½(x/c)²)`.
pub fn barron_loss(x: f64, alpha: f64, c: f64) -> f64 {
    let z = (x / c).powi(2);
    if (alpha - 2.0).abs() < 1e-9 {
        0.5 * z
    } else if alpha.abs() < 1e-9 {
        (0.5 * z).ln_1p()
    } else if alpha == f64::NEG_INFINITY {
        -(-0.5 * z).exp_m1()
    } else {
        let b = (alpha - 2.0).abs();
        b / alpha * ((z / b + 1.0).powf(0.5 * alpha) - 1.0)
    }
}

/// `∂ρ_α/∂x`: `x/c² · ((x/c)²/|α−2| + 1)^{α/2 − 1}`, with the same exact limits.
pub fn barron_derivative(x: f64, alpha: f64, c: f64) -> f64 {
    x * barron_weight_unclamped(x, alpha, c)
}

/// `ρ'(x)/x` for `x ≠ 0` (and its limit `1/c²` at 0).
fn barron_weight_unclamped(x: f64, alpha: f64, c: f64) -> f64 {
    let c2 = c * c;
    let z = x * x / c2;
    if (alpha - 2.0).abs() < 1e-9 {
        1.0 / c2
    } else if alpha.abs() < 1e-9 {
        2.0 / (x * x + 2.0 * c2)
    } else if alpha == f64::NEG_INFINITY {
        (-0.5 * z).exp() / c2
    } else if (alpha + 2.0).abs() < 1e-9 {
        // Geman–McClure (the focal sweep's kernel, ARK's moving agents): no `powf`.
        let q = 0.25 * z + 1.0;
        1.0 / (q * q * c2)
    } else if alpha >= -16.0 {
        // Every shape ARK uses. The weights are stored as f32, and f32's power is
        // several times cheaper than f64's (it was a fifth of a BA linearisation).
        let b = (alpha - 2.0).abs();
        f64::from(((z / b + 1.0) as f32).powf((0.5 * alpha - 1.0) as f32)) / c2
    } else {
        let b = (alpha - 2.0).abs();
        (z / b + 1.0).powf(0.5 * alpha - 1.0) / c2
    }
}

/// The IRLS weight `w = ρ'_α(r) / max(r, ε)` for a residual magnitude `r ≥ 0`.
pub fn barron_weight(r: f64, alpha: f64, c: f64, epsilon: f64) -> f64 {
    let r = r.abs();
    if r >= epsilon {
        barron_weight_unclamped(r, alpha, c)
    } else {
        barron_derivative(r, alpha, c) / epsilon
    }
}

/// Huber's loss scaled to `r²` inside the threshold `delta` (`2δ|r| − δ²` outside), and
/// its IRLS weight ([`huber_weight`]): `(w, ρ)`, so that `w·r = ρ'(r)/2`.
pub fn huber_loss_and_weight(r: f64, delta: f64) -> (f64, f64) {
    let a = r.abs();
    let loss = if a <= delta {
        r * r
    } else {
        2.0 * delta * a - delta * delta
    };
    (huber_weight(r, delta), loss)
}

/// Huber's IRLS weight with threshold `delta`: 1 inside, `δ/r` outside.
#[inline]
pub fn huber_weight(r: f64, delta: f64) -> f64 {
    let r = r.abs();
    if r <= delta { 1.0 } else { delta / r }
}

/// Thresholds and the dynamic shape of the three-regime map (paper Eq. 9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArkConfig {
    /// Stability at and above which a pixel is static (`α = 2`).
    pub theta_s: f64,
    /// Stability below which a pixel is an actively moving agent.
    pub theta_m: f64,
    /// Shape for moving agents, `≤ 0`: 0 is Cauchy (the paper's text), −2 is
    /// Geman–McClure (the authors' code).
    pub alpha_dyn: f64,
    /// Scale `c` of the loss, pixels.
    pub scale_px: f64,
    /// `ε` of `w = ρ'(r)/max(r, ε)`.
    pub epsilon: f64,
}

impl Default for ArkConfig {
    fn default() -> Self {
        Self {
            theta_s: 0.75,
            theta_m: 0.35,
            alpha_dyn: -2.0,
            scale_px: 1.0,
            epsilon: 1e-6,
        }
    }
}

impl ArkConfig {
    /// Barron's shape `α` for stability `s` (paper Eq. 9): 2 above `θ_s`, linear from 1
    /// to 2 between `θ_m` and `θ_s`, linear from `α_dyn` to 1 below `θ_m`.
    pub fn alpha(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, 1.0);
        if s >= self.theta_s {
            2.0
        } else if s >= self.theta_m {
            1.0 + (s - self.theta_m) / (self.theta_s - self.theta_m)
        } else {
            self.alpha_dyn + s / self.theta_m * (1.0 - self.alpha_dyn)
        }
    }
}

/// Temporal stability of one pixel from its cosine similarities over a keyframe's edges
/// (paper Eq. 8): `S = mean · (1 − var)` with the population variance, clamped to
/// `[0, 1]`. No edges give `None`.
pub fn stability(similarities: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
    for s in similarities {
        n += 1;
        sum += s;
        sum2 += s * s;
    }
    stability_from_moments(n, sum, sum2)
}

/// [`stability`] from the count, sum and sum of squares of the similarities.
pub fn stability_from_moments(count: usize, sum: f64, sum_sq: f64) -> Option<f64> {
    if count == 0 {
        return None;
    }
    let mean = sum / count as f64;
    let var = (sum_sq / count as f64 - mean * mean).max(0.0);
    Some((mean * (1.0 - var)).clamp(0.0, 1.0))
}

/// What [`Kernel::parse`] takes, for error messages.
pub const KERNEL_NAMES: &str = "off, l2, huber, ark, ark-cauchy, cauchy, gm; NAME:SCALE sets the scale in grid pixels (default 1)";

/// Which robust kernel multiplies the flow term's confidence weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kernel {
    /// No reweighting at all.
    Off,
    /// Barron with `α = 2` at scale `c`: weight `1/c²` everywhere.
    L2 {
        /// Scale, pixels.
        scale_px: f64,
    },
    /// Huber with threshold `δ` pixels.
    Huber {
        /// Threshold, pixels.
        delta_px: f64,
    },
    /// The adaptive robust kernel: shape per pixel from the stability field.
    Ark(ArkConfig),
    /// Barron's loss with one fixed shape `α` everywhere (`α = −2`: Geman–McClure).
    Barron {
        /// Shape.
        alpha: f64,
        /// Scale, pixels.
        scale_px: f64,
    },
}

impl Kernel {
    /// The weight for residual magnitude `r` (pixels) at stability `s` (used by ARK
    /// only).
    #[inline]
    pub fn weight(&self, r: f64, s: f64) -> f64 {
        match *self {
            Kernel::Off => 1.0,
            Kernel::L2 { scale_px } => 1.0 / (scale_px * scale_px),
            Kernel::Huber { delta_px } => huber_weight(r, delta_px),
            Kernel::Ark(cfg) => barron_weight(r, cfg.alpha(s), cfg.scale_px, cfg.epsilon),
            Kernel::Barron { alpha, scale_px } => barron_weight(r, alpha, scale_px, 1e-6),
        }
    }

    /// Parses `off | l2 | huber | ark | ark-cauchy | cauchy | gm`, each but `off`
    /// optionally followed by `:SCALE`, the scale (Huber's threshold) in grid pixels
    /// (default 1): ARK with `α_dyn = −2`, `ark-cauchy` with `α_dyn = 0`, `cauchy` and
    /// `gm` Barron's `α = 0` and `α = −2` everywhere. `None` for anything else, a scale
    /// that is not a positive number included.
    pub fn parse(name: &str) -> Option<Self> {
        if name == "off" {
            return Some(Kernel::Off);
        }
        let (kind, scale) = match name.split_once(':') {
            Some((kind, scale)) => {
                let scale: f64 = scale.parse().ok()?;
                (kind, (scale > 0.0 && scale.is_finite()).then_some(scale)?)
            }
            None => (name, 1.0),
        };
        let ark = |alpha_dyn| {
            Kernel::Ark(ArkConfig {
                alpha_dyn,
                scale_px: scale,
                ..ArkConfig::default()
            })
        };
        Some(match kind {
            "l2" => Kernel::L2 { scale_px: scale },
            "huber" => Kernel::Huber { delta_px: scale },
            "ark" => ark(ArkConfig::default().alpha_dyn),
            "ark-cauchy" => ark(0.0),
            "cauchy" => Kernel::Barron {
                alpha: 0.0,
                scale_px: scale,
            },
            "gm" => Kernel::Barron {
                alpha: -2.0,
                scale_px: scale,
            },
            _ => return None,
        })
    }
}

mod lanes;
pub use lanes::WEIGHT_LANES;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn huber_loss_is_quadratic_inside_and_its_weight_is_half_its_slope_over_r() {
        for &(r, delta) in &[(0.01, 0.02), (-0.015, 0.02), (0.05, 0.02), (-0.3, 0.1)] {
            let (w, rho) = huber_loss_and_weight(r, delta);
            if r.abs() <= delta {
                assert!(close(rho, r * r) && close(w, 1.0));
            } else {
                assert!(close(rho, 2.0 * delta * r.abs() - delta * delta));
            }
            assert!(close(w, huber_weight(r, delta)));
            // w·r = ρ'(r)/2, by central differences.
            let h = 1e-7;
            let slope = (huber_loss_and_weight(r + h, delta).1
                - huber_loss_and_weight(r - h, delta).1)
                / (2.0 * h);
            assert!((w * r - 0.5 * slope).abs() < 1e-6, "{r} {delta}");
        }
        // An infinite threshold is the plain square.
        assert_eq!(huber_loss_and_weight(3.0, f64::INFINITY), (1.0, 9.0));
    }

    #[test]
    fn special_cases_are_the_closed_forms() {
        for &x in &[0.0, 0.3, 1.0, 2.5, 10.0] {
            for &c in &[0.5, 1.0, 2.0] {
                let z = (x / c) * (x / c);
                assert!(close(barron_loss(x, 2.0, c), 0.5 * z));
                assert!(close(barron_loss(x, 0.0, c), (0.5 * z + 1.0).ln()));
                assert!(close(barron_loss(x, -2.0, c), 2.0 * z / (z + 4.0)));
                assert!(close(
                    barron_loss(x, f64::NEG_INFINITY, c),
                    1.0 - (-0.5 * z).exp()
                ));
                assert!(close(barron_loss(x, 1.0, c), (z + 1.0).sqrt() - 1.0));
                if x > 0.0 {
                    let w = |a| barron_weight(x, a, c, 1e-9);
                    assert!(close(w(2.0), 1.0 / (c * c)));
                    assert!(close(w(0.0), 2.0 / (x * x + 2.0 * c * c)));
                    // Geman–McClure: ρ = 2z/(z+4) → ρ'/x = 16 / (c² (z + 4)²).
                    assert!(close(w(-2.0), 16.0 / (c * c * (z + 4.0).powi(2))));
                    // Its own branch agrees with the general form beside it.
                    let (a, b) = (w(-2.0), w(-2.0 + 1e-8));
                    assert!((a - b).abs() <= 1e-6 * a.abs().max(b.abs()), "{a} vs {b}");
                    assert!(close(w(f64::NEG_INFINITY), (-0.5 * z).exp() / (c * c)));
                }
            }
        }
    }

    proptest! {
        #[test]
        fn general_form_approaches_its_limits(x in 0.0..8.0f64, c in 0.3..3.0f64) {
            let near = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * (1.0 + b.abs());
            prop_assert!(near(barron_loss(x, 2.0 + 1e-7, c), barron_loss(x, 2.0, c), 1e-5));
            prop_assert!(near(barron_loss(x, 1e-7, c), barron_loss(x, 0.0, c), 1e-5));
            prop_assert!(near(barron_loss(x, -1e7, c), barron_loss(x, f64::NEG_INFINITY, c), 1e-5));
            prop_assert!(near(barron_weight(x, -1e7, c, 1e-9),
                barron_weight(x, f64::NEG_INFINITY, c, 1e-9), 1e-5));
        }

        #[test]
        fn derivative_matches_finite_differences(x in 0.01..8.0f64, alpha in -6.0..2.0f64,
            c in 0.3..3.0f64) {
            let h = 1e-6;
            for a in [alpha, 2.0, 0.0, f64::NEG_INFINITY] {
                let numeric = (barron_loss(x + h, a, c) - barron_loss(x - h, a, c)) / (2.0 * h);
                let analytic = barron_derivative(x, a, c);
                prop_assert!((numeric - analytic).abs() <= 1e-5 * (1.0 + analytic.abs()),
                    "α {a}: {numeric} vs {analytic}");
            }
        }
    }

    #[test]
    fn three_regimes_are_continuous_and_ordered() {
        let cfg = ArkConfig::default();
        assert_eq!(cfg.alpha(1.0), 2.0);
        assert_eq!(cfg.alpha(0.75), 2.0);
        assert!((cfg.alpha(0.75 - 1e-12) - 2.0).abs() < 1e-9);
        assert!((cfg.alpha(0.35) - 1.0).abs() < 1e-12);
        assert!((cfg.alpha(0.35 - 1e-12) - 1.0).abs() < 1e-9);
        assert_eq!(cfg.alpha(0.0), -2.0);
        let cauchy = ArkConfig {
            alpha_dyn: 0.0,
            ..cfg
        };
        assert_eq!(cauchy.alpha(0.0), 0.0);
        // Lower stability never gives a weaker-tailed (larger α) kernel.
        let mut last = f64::INFINITY;
        for k in 0..=100 {
            let a = cfg.alpha(1.0 - k as f64 / 100.0);
            assert!(a <= last + 1e-12);
            last = a;
        }
        // At a 5 px residual the moving-agent weight is far below the static one.
        let w = |s| Kernel::Ark(cfg).weight(5.0, s);
        assert!(w(0.9) > 20.0 * w(0.1), "{} {}", w(0.9), w(0.1));
    }

    #[test]
    fn stability_flags_low_and_varying_similarity() {
        let s = |v: &[f64]| stability(v.iter().copied()).expect("edges");
        assert!(s(&[0.98, 0.97, 0.99]) > 0.9);
        assert!(s(&[0.1, 0.2, 0.05]) < 0.35);
        // A displaced object: similar in some edges, not in others.
        let displaced = s(&[0.95, 0.95, 0.1, 0.1]);
        assert!(displaced < s(&[0.95, 0.95, 0.95, 0.95]));
        assert!(stability(std::iter::empty()).is_none());
        assert_eq!(s(&[-0.5]), 0.0);
    }

    #[test]
    fn kernel_switch_parses_every_name() {
        for n in ["off", "l2", "huber", "ark", "ark-cauchy", "cauchy", "gm"] {
            assert!(Kernel::parse(n).is_some(), "{n}");
        }
        assert_eq!(
            Kernel::parse("huber"),
            Some(Kernel::Huber { delta_px: 1.0 })
        );
        assert_eq!(
            Kernel::parse("huber:0.3"),
            Some(Kernel::Huber { delta_px: 0.3 })
        );
        assert_eq!(
            Kernel::parse("gm:0.5"),
            Some(Kernel::Barron {
                alpha: -2.0,
                scale_px: 0.5
            })
        );
        let Some(Kernel::Ark(a)) = Kernel::parse("ark-cauchy:0.25") else {
            panic!("ark-cauchy:0.25 is ARK");
        };
        assert_eq!((a.alpha_dyn, a.scale_px), (0.0, 0.25));
        for bad in [
            "cauchy2", "huber:", "huber:x", "huber:-1", "huber:0", "l2:inf", "off:1", "x:1",
        ] {
            assert!(Kernel::parse(bad).is_none(), "{bad}");
        }
        assert_eq!(Kernel::Off.weight(100.0, 0.0), 1.0);
        assert_eq!(Kernel::Huber { delta_px: 2.0 }.weight(4.0, 0.0), 0.5);
    }
}
