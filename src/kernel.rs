//! The MPS weight function and the lattice constants `n0` and `lambda`
//! (Koshizuka & Oka 1996; Kanetsuki & Nakata, Sec. 2.1).

use crate::geometry::Vector;

/// MPS weight `w(r) = re / r - 1` for `0 < r <= re`, else `0` (paper, Sec. 2.1).
/// At `r = 0` it is infinite; callers never pass coincident particles.
#[inline(always)]
pub fn weight(r: f64, re: f64) -> f64 {
    if r < re {
        re / r - 1.0
    } else {
        0.0
    }
}

/// `out[k] = w(sqrt(r2[k]))` for the squared distances `r2` (`out` as long): in AVX2 where
/// the CPU has it, 4 lanes of the same operations (square roots and divisions are exact:
/// the same bits as one at a time), about twice the 2 lanes of the portable build.
#[inline]
pub fn weights_of_squared(r2: &[f64], out: &mut [f64], re: f64) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2.
        unsafe { weights_avx2(r2, out, re) };
        return;
    }
    weights_portable(r2, out, re);
}

/// [`weights_of_squared`] compiled for AVX2.
///
/// # Safety
/// The CPU supports AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn weights_avx2(r2: &[f64], out: &mut [f64], re: f64) {
    weights_portable(r2, out, re);
}

#[inline(always)]
fn weights_portable(r2: &[f64], out: &mut [f64], re: f64) {
    for (w, &r2) in out.iter_mut().zip(r2) {
        *w = weight(r2.sqrt(), re);
    }
}

/// Constants of the initial lattice: `n0` (particle number density of an interior
/// particle) and `lambda = sum r^2 w / sum w` (Laplacian model coefficient).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatticeConstants {
    pub n0: f64,
    pub lambda: f64,
}

/// Visit the offsets of a square (2D) or cubic (3D) lattice of spacing `l` within `radius`
/// of the origin, the origin itself excluded.
pub fn for_each_lattice_offset<const D: usize>(
    l: f64,
    radius: f64,
    mut visit: impl FnMut(Vector<D>),
) {
    let k = (radius / l).ceil() as i64;
    let side = (2 * k + 1) as usize;
    let total = side.pow(D as u32);
    for idx in 0..total {
        let mut rest = idx;
        let mut e = Vector::<D>::zeros();
        for c in 0..D {
            e[c] = ((rest % side) as i64 - k) as f64 * l;
            rest /= side;
        }
        let r = e.norm();
        if r > 0.0 && r <= radius {
            visit(e);
        }
    }
}

/// `n0` and `lambda` of an interior particle of a square/cubic lattice of spacing `l`.
pub fn lattice_constants<const D: usize>(l: f64, re: f64) -> LatticeConstants {
    let (mut sw, mut sr2w) = (0.0, 0.0);
    for_each_lattice_offset::<D>(l, re, |e| {
        let r = e.norm();
        let w = weight(r, re);
        sw += w;
        sr2w += r * r * w;
    });
    LatticeConstants {
        n0: sw,
        lambda: sr2w / sw,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_of_squared_give_the_weights_bits() {
        let re = 0.031;
        // Squared distances from near 0 to beyond `re^2`, at 37 lengths (the AVX2 path's
        // 4 lanes and a remainder), and `re^2` itself.
        let mut r2: Vec<f64> = (1..37)
            .map(|k| (re * 1.1 * k as f64 / 36.0).powi(2))
            .collect();
        r2.push(re * re);
        let mut out = vec![f64::NAN; r2.len()];
        weights_of_squared(&r2, &mut out, re);
        for (&d2, &w) in r2.iter().zip(&out) {
            assert_eq!(w.to_bits(), weight(d2.sqrt(), re).to_bits(), "r2 = {d2}");
        }
        assert_eq!(out[36], 0.0);
        assert!(out[0] > 30.0 && out[35] == 0.0);
    }

    #[test]
    fn weight_is_zero_beyond_re_and_decreasing() {
        let re = 3.1;
        assert_eq!(weight(3.1, re), 0.0);
        assert_eq!(weight(4.0, re), 0.0);
        let mut prev = f64::INFINITY;
        for k in 1..310 {
            let w = weight(k as f64 * 0.01, re);
            assert!(w < prev && w >= 0.0);
            prev = w;
        }
    }

    /// Hand values for `re = 2.1 l`: neighbours at r = 1 (4), sqrt 2 (4), 2 (4) in 2D.
    #[test]
    fn n0_and_lambda_2d_hand_values() {
        let c = lattice_constants::<2>(1.0, 2.1);
        let w1 = 1.1;
        let w2 = 2.1 / 2f64.sqrt() - 1.0;
        let w3 = 0.05;
        let n0 = 4.0 * (w1 + w2 + w3);
        let lambda = 4.0 * (w1 + 2.0 * w2 + 4.0 * w3) / n0;
        assert!((c.n0 - n0).abs() < 1e-12, "{} vs {n0}", c.n0);
        assert!((c.lambda - lambda).abs() < 1e-12);
        // lambda scales with l^2, n0 does not depend on l.
        let c2 = lattice_constants::<2>(0.01, 0.021);
        assert!((c2.n0 - n0).abs() < 1e-9);
        assert!((c2.lambda - lambda * 1e-4).abs() < 1e-15);
    }

    /// Hand values for `re = 1.5 l` in 3D: 6 faces at r = 1, 12 edges at r = sqrt 2.
    #[test]
    fn n0_and_lambda_3d_hand_values() {
        let c = lattice_constants::<3>(1.0, 1.5);
        let w1 = 0.5;
        let w2 = 1.5 / 2f64.sqrt() - 1.0;
        let n0 = 6.0 * w1 + 12.0 * w2;
        let lambda = (6.0 * w1 + 12.0 * 2.0 * w2) / n0;
        assert!((c.n0 - n0).abs() < 1e-12);
        assert!((c.lambda - lambda).abs() < 1e-12);
    }
}
