//! The reference neighbourhood of a wetted wall: a half-space of lattice particles.

/// The number of particles a half-space filled with a square (cubic) lattice of spacing
/// `l` puts within `re` of a point on its flat wall: lattice points at `(i + 1/2) l`
/// along the wall and `(k + 1/2) l`, `k >= 0`, from it (the wall midway between two
/// lattice planes, where the MPS wall weight puts it). 16 in 2D and 68 in 3D at
/// `re = 3.1 l`.
pub fn half_space_count<const D: usize>(l: f64, re: f64) -> usize {
    let m = (re / l).ceil() as i64 + 1;
    let side = (2 * m) as usize;
    let lateral = side.pow(D as u32 - 1);
    let mut count = 0;
    for k in 0..m {
        let z = (k as f64 + 0.5) * l;
        for t in 0..lateral {
            let mut rest = t;
            let mut r2 = z * z;
            for _ in 1..D {
                let y = ((rest % side) as i64 - m) as f64 * l + 0.5 * l;
                rest /= side;
                r2 += y * y;
            }
            count += usize::from(r2 < re * re);
        }
    }
    count
}
