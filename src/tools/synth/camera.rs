//! The camera above the block: a slightly tilted pinhole with barrel distortion, mapping
//! plane points of the top surface, and of the bottom edges of the walls, to image pixels.

/// Maps plane coordinates (pixels at the image centre, relative to the principal point) to
/// image coordinates (pixel centres at integers).
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Camera {
    /// Principal point in the image.
    pub principal: [f64; 2],
    /// Projective tilt terms: the scale is `1 / (1 + tilt · q)` at plane point `q`.
    pub tilt: [f64; 2],
    /// Radial distortion `1 + k1 r² + k2 r⁴`, `r` relative to `norm_radius` (barrel: < 0).
    pub k1: f64,
    pub k2: f64,
    pub norm_radius: f64,
    /// How much smaller the bottom edges of the walls look than the top edges, about the
    /// point below the camera: `block height / (camera height above the table)`.
    pub bottom_shrink: f64,
}

impl Camera {
    /// Where a point of the top surface appears.
    pub(crate) fn project(&self, q: [f64; 2]) -> [f64; 2] {
        let w = 1.0 + self.tilt[0] * q[0] + self.tilt[1] * q[1];
        let (x, y) = (q[0] / w, q[1] / w);
        let r2 = (x * x + y * y) / (self.norm_radius * self.norm_radius);
        let f = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        [self.principal[0] + x * f, self.principal[1] + y * f]
    }

    /// Where the same point of a wall appears on the wall's bottom edge, on the table.
    pub(crate) fn project_bottom(&self, q: [f64; 2]) -> [f64; 2] {
        let s = 1.0 - self.bottom_shrink;
        self.project([q[0] * s, q[1] * s])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn barrel_pulls_corners_in_and_keeps_the_centre() {
        let cam = Camera {
            principal: [639.5, 479.5],
            tilt: [0.0, 0.0],
            k1: -0.02,
            k2: 0.0,
            norm_radius: 800.0,
            bottom_shrink: 0.01,
        };
        assert_eq!(cam.project([0.0, 0.0]), [639.5, 479.5]);
        let corner = cam.project([640.0, 480.0]);
        assert!((corner[0] - (639.5 + 640.0 * 0.98)).abs() < 1e-9);
        let bottom = cam.project_bottom([640.0, 480.0]);
        assert!(bottom[0] < corner[0] && bottom[1] < corner[1]);
    }
}
