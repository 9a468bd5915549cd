//! Route comparison for diversity: the discrete Frechet distance between two resampled paths,
//! and the apex of a path (where its route is decided, the centre of a diversity keep-out).

use crate::math::{Point, Real};

/// Discrete Frechet distance between two point sequences (Eiter and Mannila), O(n m) with one
/// scratch row pair.
pub fn discrete_frechet(a: &[Point], b: &[Point]) -> Real {
    if a.is_empty() || b.is_empty() {
        return Real::INFINITY;
    }
    let m = b.len();
    let mut prev: Vec<Real> = vec![0.0; m];
    let mut cur: Vec<Real> = vec![0.0; m];
    for (i, pa) in a.iter().enumerate() {
        for (j, pb) in b.iter().enumerate() {
            let d = (pa - pb).norm();
            cur[j] = if i == 0 && j == 0 {
                d
            } else if i == 0 {
                cur[j - 1].max(d)
            } else if j == 0 {
                prev[0].max(d)
            } else {
                prev[j].min(prev[j - 1]).min(cur[j - 1]).max(d)
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// The point of `path` farthest from the chord between its ends: where its route is decided.
pub(super) fn apex(path: &[Point]) -> Option<Point> {
    let (a, b) = (path.first()?, path.last()?);
    let ab = b - a;
    let len2 = ab.norm_squared();
    let mut best = (Real::NEG_INFINITY, *path.get(path.len() / 2)?);
    for p in path {
        let t = if len2 > 0.0 {
            ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (p - (a + ab * t)).norm();
        if d > best.0 + 1e-12 {
            best = (d, *p);
        }
    }
    Some(best.1)
}
