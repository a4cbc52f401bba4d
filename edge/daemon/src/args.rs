//! Validated numeric command-line values: every number `rvipe` takes goes through one
//! of these (clap `value_parser`s), so a value out of range is one clear error that
//! names the range and the unit, never a panic further on.

use rvipe_slam::kernel::{KERNEL_NAMES, Kernel};

/// A finite `f64` in `[min, max]`, named with its unit in errors.
#[derive(Debug, Clone, Copy)]
pub struct Bounded {
    /// Smallest value taken.
    pub min: f64,
    /// Largest value taken.
    pub max: f64,
    /// Whether `min` itself is taken (else only values above it).
    pub min_inclusive: bool,
    /// The unit, as the error says it ("seconds", "frames per second").
    pub unit: &'static str,
}

impl Bounded {
    /// Parses `text` as a number in range.
    pub fn parse(&self, text: &str) -> Result<f64, String> {
        let value: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("'{text}' is not a number ({})", self.range()))?;
        let above = if self.min_inclusive {
            value >= self.min
        } else {
            value > self.min
        };
        if value.is_finite() && above && value <= self.max {
            Ok(value)
        } else {
            Err(format!("'{text}' is out of range ({})", self.range()))
        }
    }

    fn range(&self) -> String {
        let open = if self.min_inclusive { '[' } else { '(' };
        format!(
            "a finite number of {} in {open}{}, {}]",
            self.unit, self.min, self.max
        )
    }
}

/// A wait or a time box, seconds: 0 to one day.
pub const SECONDS: Bounded = Bounded {
    min: 0.0,
    max: 86_400.0,
    min_inclusive: true,
    unit: "seconds",
};

/// An age limit or a time box, milliseconds: 0 to one day.
pub const MILLISECONDS: Bounded = Bounded {
    min: 0.0,
    max: 86_400_000.0,
    min_inclusive: true,
    unit: "milliseconds",
};

/// A frame rate: 0 (as fast as the source) to 1000 frames per second.
pub const FRAME_RATE: Bounded = Bounded {
    min: 0.0,
    max: 1000.0,
    min_inclusive: true,
    unit: "frames per second",
};

/// A voxel side in map units: above 0, at most 1000.
pub const VOXEL: Bounded = Bounded {
    min: 0.0,
    max: 1000.0,
    min_inclusive: false,
    unit: "map units",
};

/// A flow threshold in grid pixels: above 0, at most 1000.
pub const GRID_PIXELS: Bounded = Bounded {
    min: 0.0,
    max: 1000.0,
    min_inclusive: false,
    unit: "grid pixels",
};

/// A score threshold: relevancy in [0, 1] or a cosine in [−1, 1].
pub const SCORE: Bounded = Bounded {
    min: -1.0,
    max: 1.0,
    min_inclusive: true,
    unit: "score",
};

/// The largest image side `rvipe sim` renders, pixels.
pub const MAX_IMAGE_SIDE: usize = 8192;

/// `--threshold`: a score.
pub fn score(text: &str) -> Result<f32, String> {
    SCORE.parse(text).map(|v| v as f32)
}

/// `--width`, `--height`: pixels, 16 to [`MAX_IMAGE_SIDE`].
pub fn image_side(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(v) if (16..=MAX_IMAGE_SIDE).contains(&v) => Ok(v),
        _ => Err(format!(
            "image size '{text}' is not a whole number of pixels in [16, {MAX_IMAGE_SIDE}]"
        )),
    }
}

/// `--timeout`, `--once`, `--idle-exit`: seconds.
pub fn seconds(text: &str) -> Result<f64, String> {
    SECONDS.parse(text)
}

/// `--max-age-ms`, `--ba-budget-ms`: milliseconds.
pub fn milliseconds(text: &str) -> Result<f64, String> {
    MILLISECONDS.parse(text)
}

/// `--rate`: frames per second, 0 (as fast as the source) or at least
/// [`MIN_FRAME_RATE`].
pub fn frame_rate(text: &str) -> Result<f64, String> {
    let rate = FRAME_RATE.parse(text)?;
    if rate != 0.0 && rate < MIN_FRAME_RATE {
        return Err(format!(
            "'{text}' frames per second: 0 (as fast as the source) or at least {MIN_FRAME_RATE}"
        ));
    }
    Ok(rate)
}

/// The slowest rate taken other than 0: a frame every 1000 seconds.
pub const MIN_FRAME_RATE: f64 = 0.001;

/// `--voxel`: map units.
pub fn voxel(text: &str) -> Result<f64, String> {
    VOXEL.parse(text)
}

/// `--keyframe-flow`: grid pixels.
pub fn grid_pixels(text: &str) -> Result<f32, String> {
    GRID_PIXELS.parse(text).map(|v| v as f32)
}

/// A robust kernel `NAME` or `NAME:SCALE`, with an error that says which part is wrong.
pub fn kernel(text: &str) -> Result<Kernel, String> {
    if let Some((name, scale)) = text.split_once(':') {
        GRID_PIXELS
            .parse(scale)
            .map_err(|e| format!("kernel '{name}': scale {e}"))?;
    }
    Kernel::parse(text).ok_or_else(|| format!("unknown kernel '{text}' ({KERNEL_NAMES})"))
}

/// `--kernel`: the name as given, once [`kernel`] takes it.
pub fn kernel_name(text: &str) -> Result<String, String> {
    kernel(text).map(|_| text.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_out_of_range_or_not_finite_are_refused_with_their_unit() {
        for bad in ["inf", "-inf", "nan", "-1", "1e300", "x", ""] {
            let e = seconds(bad).unwrap_err();
            assert!(e.contains("seconds"), "{bad}: {e}");
        }
        assert_eq!(seconds("0"), Ok(0.0));
        assert_eq!(seconds(" 2.5 "), Ok(2.5));
        assert!(frame_rate("1e-300").is_err(), "a frame every 1e300 s");
        assert_eq!(frame_rate("0"), Ok(0.0));
        assert!(frame_rate("1e9").is_err());
        for bad in ["0", "-1", "nan", "inf"] {
            assert!(voxel(bad).is_err(), "{bad}");
        }
        assert_eq!(voxel("0.05"), Ok(0.05));
        assert!(grid_pixels("0").is_err());
    }

    #[test]
    fn a_kernel_error_names_the_wrong_part() {
        let e = kernel("huber:-1").unwrap_err();
        assert!(e.contains("scale") && e.contains("grid pixels"), "{e}");
        let e = kernel("hubr").unwrap_err();
        assert!(e.contains("unknown kernel 'hubr'"), "{e}");
        assert!(kernel("huber:0.3").is_ok() && kernel("off").is_ok());
    }
}
