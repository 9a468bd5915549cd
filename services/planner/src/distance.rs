//! Closed-form distances for the shapes the whole-arm check meets most: a capsule (a segment
//! swept by a ball) against a box, a ball or another capsule; a point (a ball's centre) against
//! a box; and a lower bound for a box against a box.
//!
//! Contract: every function but [`box_box_lower_bound`] returns the exact Euclidean distance
//! between the shapes (0 when they touch or overlap), up to floating-point rounding, with no
//! iteration budget: unlike GJK they cannot stop early on an approximation. The box pair gets a
//! lower bound instead (the widest gap between the boxes' shadows on their six face normals),
//! for a checker that only needs to know the pair is far enough apart. The checker
//! ([`crate::collision`]) uses them in place of parry's general queries for these pairs and
//! falls back to parry for the others; the tests compare them with parry.

use crate::math::{Point, Pose, Real, Vec3};

/// Distance between the segment `a`-`b` and the point `p`.
pub(crate) fn segment_point(a: &Point, b: &Point, p: &Point) -> Real {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm()
}

/// Distance between the segments `p1`-`q1` and `p2`-`q2` (closest points of two segments:
/// the unconstrained minimum clamped to the square, then each parameter re-solved for the
/// other's clamped value).
pub(crate) fn segment_segment(p1: &Point, q1: &Point, p2: &Point, q2: &Point) -> Real {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    const EPS: Real = 1e-18;
    let (s, t);
    if a <= EPS && e <= EPS {
        return r.norm();
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    ((p1 + d1 * s) - (p2 + d2 * t)).norm()
}

/// Distance between the segment `a`-`b` and the axis-aligned box `[-half, half]` (both in the
/// box's frame). The squared distance of `a + t (b - a)` to the box is convex and, between the
/// parameters where the segment crosses a face plane, a quadratic in `t`: each piece's
/// minimum is solved exactly and the smallest kept.
pub(crate) fn segment_box(a: &Point, b: &Point, half: &Vec3) -> Real {
    let d = b - a;
    // Breakpoints: where a coordinate crosses -h or +h, inside (0, 1).
    let mut ts = [0.0; 8];
    let mut n = 0;
    ts[n] = 0.0;
    n += 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for bound in [-half[i], half[i]] {
                let t = (bound - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    let ts = &mut ts[..n];
    ts.sort_unstable_by(Real::total_cmp);
    let sq_at = |t: Real| -> Real {
        let mut s = 0.0;
        for i in 0..3 {
            let x = a[i] + d[i] * t;
            let g = (x.abs() - half[i]).max(0.0);
            s += g * g;
        }
        s
    };
    let mut best = sq_at(0.0).min(sq_at(1.0));
    for w in ts.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        if t1 <= t0 {
            continue;
        }
        let mid = 0.5 * (t0 + t1);
        // Which side of each slab the piece is on fixes the quadratic.
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + d[i] * mid;
            let bound = if x > half[i] {
                half[i]
            } else if x < -half[i] {
                -half[i]
            } else {
                continue;
            };
            num += (a[i] - bound) * d[i];
            den += d[i] * d[i];
        }
        let t = if den > 0.0 {
            (-num / den).clamp(t0, t1)
        } else {
            mid
        };
        best = best.min(sq_at(t));
    }
    best.sqrt()
}

/// Distance between the point `p` and the axis-aligned box `[-half, half]` (both in the box's
/// frame).
pub(crate) fn point_box(p: &Point, half: &Vec3) -> Real {
    let mut s = 0.0;
    for i in 0..3 {
        let g = (p[i].abs() - half[i]).max(0.0);
        s += g * g;
    }
    s.sqrt()
}

/// A lower bound on the distance between the box `[-half_a, half_a]` (in its own frame) and
/// the box `[-half_b, half_b]` placed by `a_from_b`: the widest gap between the two boxes'
/// shadows on one of the six face normals, 0 when every pair of shadows overlaps. The shadows
/// of two sets on a unit direction are never farther apart than the sets, so this never
/// exceeds the distance; it equals it when the closest features are a face and what lies
/// squarely in front of it.
pub(crate) fn box_box_lower_bound(half_a: &Vec3, a_from_b: &Pose, half_b: &Vec3) -> Real {
    let r = a_from_b.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = a_from_b.translation.vector;
    let mut gap: Real = 0.0;
    for i in 0..3 {
        // A's axis i: B's half-width on it is sum_j |R_ij| hb_j.
        let reach_b =
            r[(i, 0)].abs() * half_b[0] + r[(i, 1)].abs() * half_b[1] + r[(i, 2)].abs() * half_b[2];
        gap = gap.max(t[i].abs() - half_a[i] - reach_b);
        // B's axis i (column i of R in A's frame): A's half-width on it is sum_j |R_ji| ha_j.
        let reach_a =
            r[(0, i)].abs() * half_a[0] + r[(1, i)].abs() * half_a[1] + r[(2, i)].abs() * half_a[2];
        let centre = t[0] * r[(0, i)] + t[1] * r[(1, i)] + t[2] * r[(2, i)];
        gap = gap.max(centre.abs() - half_b[i] - reach_a);
    }
    gap
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Pose;
    use crate::seeds;
    use parry3d_f64::query;
    use parry3d_f64::shape::{Ball, Capsule, Cuboid};
    use rand_chacha::ChaCha8Rng;

    fn unit(rng: &mut ChaCha8Rng) -> Real {
        crate::seeds::unit_f64(rng) * 2.0 - 1.0
    }

    /// Minimum over a fine grid of the segments' parameters, refined around the best cell: an
    /// independent reference (slow, exact to ~1e-9 for these sizes).
    fn brute(f: impl Fn(Real, Real) -> Real) -> Real {
        let n = 200;
        let mut best = (Real::INFINITY, 0.0, 0.0);
        for i in 0..=n {
            for j in 0..=n {
                let (s, t) = (i as Real / n as Real, j as Real / n as Real);
                let v = f(s, t);
                if v < best.0 {
                    best = (v, s, t);
                }
            }
        }
        let mut step = 1.0 / n as Real;
        for _ in 0..60 {
            let (_, s0, t0) = best;
            for di in -2..=2 {
                for dj in -2..=2 {
                    let s = (s0 + di as Real * step * 0.5).clamp(0.0, 1.0);
                    let t = (t0 + dj as Real * step * 0.5).clamp(0.0, 1.0);
                    let v = f(s, t);
                    if v < best.0 {
                        best = (v, s, t);
                    }
                }
            }
            step *= 0.7;
        }
        best.0
    }

    fn point(rng: &mut ChaCha8Rng, scale: Real) -> Point {
        Point::new(unit(rng) * scale, unit(rng) * scale, unit(rng) * scale)
    }

    #[test]
    fn capsule_box_matches_parry() {
        let mut rng = seeds::rng(11, 0);
        for _ in 0..300 {
            let half = Vec3::new(
                0.01 + crate::seeds::unit_f64(&mut rng) * 0.3,
                0.01 + crate::seeds::unit_f64(&mut rng) * 0.3,
                0.01 + crate::seeds::unit_f64(&mut rng) * 0.3,
            );
            let (a, b) = (point(&mut rng, 0.6), point(&mut rng, 0.6));
            let r = crate::seeds::unit_f64(&mut rng) * 0.05;
            let ours = (segment_box(&a, &b, &half) - r).max(0.0);
            let parry = query::distance(
                &Pose::identity(),
                &Capsule::new(a, b, r),
                &Pose::identity(),
                &Cuboid::new(half),
            )
            .expect("supported");
            let reference = brute(|t, _| {
                let p = a + (b - a) * t;
                let g = p.coords.abs() - half;
                g.map(|x| x.max(0.0)).norm()
            });
            assert!((segment_box(&a, &b, &half) - reference).abs() < 1e-9);
            // parry's GJK stops at its own tolerance.
            assert!(
                (ours - parry).abs() < 1e-4,
                "{a} {b} {half}: {ours} vs {parry}"
            );
        }
    }

    #[test]
    fn capsule_capsule_and_ball_match_parry() {
        let mut rng = seeds::rng(12, 0);
        for _ in 0..300 {
            let (a, b, c, d) = (
                point(&mut rng, 0.5),
                point(&mut rng, 0.5),
                point(&mut rng, 0.5),
                point(&mut rng, 0.5),
            );
            let (r1, r2) = (
                crate::seeds::unit_f64(&mut rng) * 0.05,
                crate::seeds::unit_f64(&mut rng) * 0.05,
            );
            let reference = brute(|s, t| ((a + (b - a) * s) - (c + (d - c) * t)).norm());
            assert!((segment_segment(&a, &b, &c, &d) - reference).abs() < 1e-9);
            let ours = (segment_segment(&a, &b, &c, &d) - r1 - r2).max(0.0);
            let parry = query::distance(
                &Pose::identity(),
                &Capsule::new(a, b, r1),
                &Pose::identity(),
                &Capsule::new(c, d, r2),
            )
            .expect("supported");
            assert!((ours - parry).abs() < 1e-4, "{ours} vs {parry}");
            let ours = (segment_point(&a, &b, &c) - r1 - r2).max(0.0);
            let parry = query::distance(
                &Pose::identity(),
                &Capsule::new(a, b, r1),
                &Pose::translation(c.x, c.y, c.z),
                &Ball::new(r2),
            )
            .expect("supported");
            assert!((ours - parry).abs() < 1e-4, "{ours} vs {parry}");
        }
    }

    fn rotation(rng: &mut ChaCha8Rng) -> Pose {
        let axis = Vec3::new(unit(rng), unit(rng), unit(rng)) + Vec3::new(1e-3, 0.0, 0.0);
        Pose::rotation(axis.normalize() * (unit(rng) * std::f64::consts::PI))
    }

    #[test]
    fn point_box_matches_parry_and_the_box_bound_never_exceeds_it() {
        let mut rng = seeds::rng(13, 0);
        let mut tight = 0;
        for _ in 0..400 {
            let half = |rng: &mut ChaCha8Rng| {
                Vec3::new(
                    0.01 + crate::seeds::unit_f64(rng) * 0.2,
                    0.01 + crate::seeds::unit_f64(rng) * 0.2,
                    0.01 + crate::seeds::unit_f64(rng) * 0.2,
                )
            };
            let (ha, hb) = (half(&mut rng), half(&mut rng));
            let c = point(&mut rng, 0.6);
            let ours = point_box(&c, &ha);
            let parry = query::distance(
                &Pose::identity(),
                &Cuboid::new(ha),
                &Pose::translation(c.x, c.y, c.z),
                &Ball::new(0.0),
            )
            .expect("supported");
            assert!((ours - parry).abs() < 1e-6, "{ours} vs {parry}");
            let a_from_b = Pose::translation(c.x, c.y, c.z) * rotation(&mut rng);
            let lb = box_box_lower_bound(&ha, &a_from_b, &hb);
            let exact = query::distance(
                &Pose::identity(),
                &Cuboid::new(ha),
                &a_from_b,
                &Cuboid::new(hb),
            )
            .expect("supported");
            assert!(lb >= 0.0 && lb <= exact + 1e-9, "{lb} > {exact}");
            if exact > 0.0 && (exact - lb) < 1e-6 {
                tight += 1;
            }
        }
        assert!(
            tight > 40,
            "the bound is exact face to vertex ({tight} of 400)"
        );
        // Face to face, squarely: exact.
        let h = Vec3::new(0.1, 0.1, 0.1);
        let lb = box_box_lower_bound(&h, &Pose::translation(0.5, 0.0, 0.0), &h);
        assert!((lb - 0.3).abs() < 1e-12);
    }

    #[test]
    fn parallel_and_degenerate_segments() {
        let p = |x, y, z| Point::new(x, y, z);
        let d = segment_segment(
            &p(0.0, 0.0, 0.0),
            &p(1.0, 0.0, 0.0),
            &p(0.5, 1.0, 0.0),
            &p(2.0, 1.0, 0.0),
        );
        assert!((d - 1.0).abs() < 1e-12);
        let d = segment_segment(
            &p(0.0, 0.0, 0.0),
            &p(0.0, 0.0, 0.0),
            &p(3.0, 4.0, 0.0),
            &p(3.0, 4.0, 0.0),
        );
        assert!((d - 5.0).abs() < 1e-12);
        let h = Vec3::new(1.0, 1.0, 1.0);
        assert_eq!(segment_box(&p(-3.0, 0.0, 0.0), &p(3.0, 0.0, 0.0), &h), 0.0);
        assert!(
            (segment_box(&p(2.0, 2.0, 0.0), &p(2.0, 2.0, 0.0), &h) - 2f64.sqrt()).abs() < 1e-12
        );
    }
}
