//! Pixel → table millimetre mapping: the `[calibration]` config section and the 3×3
//! homography it describes. The protocol carries table millimetres, never pixels.
//!
//! By default the mapping is a scale and an offset (`mm_per_px`, `origin_mm`): table x =
//! origin x + mm_per_px · pixel x, table y = origin y + mm_per_px · pixel y (the table's axes
//! run like the image's: x right, y down). A camera that is not square to the table is
//! calibrated with a full `homography` instead, which then replaces the two.

use crate::validate::Invalid;
use serde::{Deserialize, Serialize};

/// The `[calibration]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// Millimetres per pixel when no homography is given.
    pub mm_per_px: f64,
    /// Table position in mm of pixel (0, 0) when no homography is given.
    pub origin_mm: [f64; 2],
    /// Row-major 3×3 homography from pixel (x, y, 1) to table (X, Y, W), mm = (X/W, Y/W).
    pub homography: Option<[[f64; 3]; 3]>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            mm_per_px: 0.1,
            origin_mm: [0.0, 0.0],
            homography: None,
        }
    }
}

impl CalibrationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        let default = CalibrationConfig::default();
        if self.homography.is_some()
            && (self.mm_per_px != default.mm_per_px || self.origin_mm != default.origin_mm)
        {
            return Err(Invalid::new(
                "homography",
                "give either `homography` or `mm_per_px`/`origin_mm`, not both",
            ));
        }
        if !(self.mm_per_px.is_finite() && self.mm_per_px > 0.0) {
            return Err(Invalid::new(
                "mm_per_px",
                format!("{} must be a positive number", self.mm_per_px),
            ));
        }
        if !self.origin_mm.iter().all(|v| v.is_finite()) {
            return Err(Invalid::new("origin_mm", "must be finite numbers"));
        }
        self.calibration().map(|_| ())
    }

    /// The mapping this section describes; an error names the key when the homography is
    /// not finite or not invertible.
    pub fn calibration(&self) -> Result<Calibration, Invalid> {
        let h = self.homography.unwrap_or([
            [self.mm_per_px, 0.0, self.origin_mm[0]],
            [0.0, self.mm_per_px, self.origin_mm[1]],
            [0.0, 0.0, 1.0],
        ]);
        Calibration::new(h).map_err(|reason| Invalid::new("homography", reason))
    }

    /// Table position in mm of pixel position (x, y); for a section that passed `validate()`.
    /// Code mapping many points keeps the [`Calibration`] from [`Self::calibration`] instead.
    pub fn to_table(&self, x: f64, y: f64) -> (f64, f64) {
        match self.calibration() {
            Ok(c) => c.to_table(x, y),
            Err(_) => (f64::NAN, f64::NAN),
        }
    }
}

/// A validated pixel → table homography.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    h: [[f64; 3]; 3],
}

impl Calibration {
    /// Checks that `h` is finite and invertible (relative to its own scale, so a matrix in
    /// metres is as welcome as one in millimetres).
    pub fn new(h: [[f64; 3]; 3]) -> Result<Calibration, String> {
        if !h.iter().flatten().all(|v| v.is_finite()) {
            return Err("all nine entries must be finite numbers".into());
        }
        let scale = h.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let det = h[0][0] * (h[1][1] * h[2][2] - h[1][2] * h[2][1])
            - h[0][1] * (h[1][0] * h[2][2] - h[1][2] * h[2][0])
            + h[0][2] * (h[1][0] * h[2][1] - h[1][1] * h[2][0]);
        if scale == 0.0 || det.abs() <= 1e-12 * scale.powi(3) {
            return Err(format!("matrix is not invertible (determinant {det:e})"));
        }
        Ok(Calibration { h })
    }

    /// Table position in mm of pixel position (x, y). A point on the homography's horizon
    /// (W = 0) has no table position and maps to infinities.
    pub fn to_table(&self, x: f64, y: f64) -> (f64, f64) {
        let h = &self.h;
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        (
            (h[0][0] * x + h[0][1] * y + h[0][2]) / w,
            (h[1][0] * x + h[1][1] * y + h[1][2]) / w,
        )
    }
}

impl Default for Calibration {
    fn default() -> Self {
        CalibrationConfig::default()
            .calibration()
            .expect("the default calibration is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_scale_and_offset() {
        let c = CalibrationConfig {
            mm_per_px: 0.05,
            origin_mm: [10.0, -20.0],
            homography: None,
        };
        c.validate().unwrap();
        let (x, y) = c.calibration().unwrap().to_table(100.0, 200.0);
        assert!(
            (x - 15.0).abs() < 1e-12 && (y + 10.0).abs() < 1e-12,
            "{x} {y}"
        );
    }

    #[test]
    fn homography_applies_perspective_division() {
        let c = CalibrationConfig {
            homography: Some([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 4.0]]),
            ..CalibrationConfig::default()
        };
        c.validate().unwrap();
        assert_eq!(c.calibration().unwrap().to_table(4.0, 8.0), (2.0, 4.0));
    }

    #[test]
    fn singular_or_non_finite_matrix_is_refused_with_its_key() {
        for h in [
            [[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]],
            [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [[0.0; 3]; 3],
        ] {
            let c = CalibrationConfig {
                homography: Some(h),
                ..CalibrationConfig::default()
            };
            assert_eq!(c.validate().unwrap_err().key, "homography");
        }
    }

    #[test]
    fn both_forms_at_once_is_refused() {
        let c = CalibrationConfig {
            mm_per_px: 0.2,
            homography: Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            ..CalibrationConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "homography");
    }

    #[test]
    fn bad_scale_is_refused() {
        let c = CalibrationConfig {
            mm_per_px: 0.0,
            ..CalibrationConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "mm_per_px");
    }
}
