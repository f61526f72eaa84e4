//! Stateless smooth noise for surface textures (table, light panel, foils): a value at any
//! point of any surface, in any order, so the ray caster's threads need no shared state
//! and a seed gives the same frame whatever the number of threads.

/// Smooth value noise in about [-1, 1] at unit feature size: hashed values on the integer
/// lattice, blended with smoothstep weights.
pub(crate) fn noise(key: u64, x: f64, y: f64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(x - fx), smooth(y - fy));
    let v = |i: i64, j: i64| lattice_value(key, i, j);
    let top = v(ix, iy) + (v(ix + 1, iy) - v(ix, iy)) * sx;
    let bottom = v(ix, iy + 1) + (v(ix + 1, iy + 1) - v(ix, iy + 1)) * sx;
    top + (bottom - top) * sy
}

/// Three octaves of [`noise`], for textures with detail at several scales.
pub(crate) fn fractal(key: u64, x: f64, y: f64) -> f64 {
    noise(key, x, y)
        + 0.5 * noise(key ^ 1, 2.03 * x, 2.03 * y)
        + 0.25 * noise(key ^ 2, 4.1 * x, 4.1 * y)
}

/// A key for one texture of one frame.
pub(crate) fn key(seed: u64, purpose: u64) -> u64 {
    mix(seed ^ purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn lattice_value(key: u64, i: i64, j: i64) -> f64 {
    let h = mix(key
        ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// SplitMix64's finaliser: spreads every input bit over the output.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_smooth_bounded_and_keyed() {
        let (a, b) = (key(1, 7), key(2, 7));
        let mut max_step = 0.0f64;
        let mut differs = false;
        for i in 0..2000 {
            let x = i as f64 * 0.01 - 7.3;
            let v = noise(a, x, 0.37 * x);
            assert!(v.abs() <= 1.0);
            max_step = max_step.max((noise(a, x + 0.01, 0.37 * (x + 0.01)) - v).abs());
            differs |= (noise(b, x, 0.37 * x) - v).abs() > 0.1;
        }
        assert!(max_step < 0.05, "{max_step}");
        assert!(differs);
        assert_eq!(noise(a, 3.0, 4.0), lattice_value(a, 3, 4));
    }
}
