//! An incremental 3-D k-d tree over points, for RRT*'s nearest-neighbour and radius queries.
//!
//! Points are inserted one by one (never removed) and split on axis `depth % 3`; RRT* inserts
//! nodes in an order driven by uniform samples, so the tree stays shallow in practice (expected
//! depth O(log n), as for a random binary search tree). All storage is reserved up front for the
//! given capacity and queries use a reusable stack, so neither inserting nor querying allocates
//! while the tree stays within its capacity. Ties are broken by the lower index, so the answer
//! is a function of the inserted points only.

use crate::math::{Point, Real};

const NONE: u32 = u32::MAX;

/// The tree. Point `i` is the `i`-th inserted point.
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<[Real; 3]>,
    left: Vec<u32>,
    right: Vec<u32>,
    axis: Vec<u8>,
    stack: Vec<(u32, Real)>,
}

impl KdTree {
    /// An empty tree with room for `capacity` points.
    pub fn with_capacity(capacity: usize) -> Self {
        KdTree {
            points: Vec::with_capacity(capacity),
            left: Vec::with_capacity(capacity),
            right: Vec::with_capacity(capacity),
            axis: Vec::with_capacity(capacity),
            stack: Vec::with_capacity(256),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree is empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Removes every point, keeping the storage.
    pub fn clear(&mut self) {
        self.points.clear();
        self.left.clear();
        self.right.clear();
        self.axis.clear();
    }

    /// Inserts `p`; its index is the previous [`Self::len`].
    pub fn insert(&mut self, p: &Point) -> u32 {
        let idx = self.points.len() as u32;
        let q = [p.x, p.y, p.z];
        let mut depth_axis = 0u8;
        if idx > 0 {
            let mut node = 0u32;
            loop {
                let n = node as usize;
                let a = self.axis[n] as usize;
                let go_left = q[a] < self.points[n][a];
                let child = if go_left { self.left[n] } else { self.right[n] };
                if child == NONE {
                    if go_left {
                        self.left[n] = idx;
                    } else {
                        self.right[n] = idx;
                    }
                    depth_axis = ((a + 1) % 3) as u8;
                    break;
                }
                node = child;
            }
        }
        self.points.push(q);
        self.left.push(NONE);
        self.right.push(NONE);
        self.axis.push(depth_axis);
        idx
    }

    fn dist2(&self, i: usize, q: &[Real; 3]) -> Real {
        let p = &self.points[i];
        let dx = p[0] - q[0];
        let dy = p[1] - q[1];
        let dz = p[2] - q[2];
        dx * dx + dy * dy + dz * dz
    }

    /// The index of the point nearest to `p` and its squared distance (lower index on ties),
    /// or `None` for an empty tree.
    pub fn nearest(&mut self, p: &Point) -> Option<(u32, Real)> {
        if self.points.is_empty() {
            return None;
        }
        let q = [p.x, p.y, p.z];
        let mut best = (NONE, Real::INFINITY);
        self.stack.clear();
        self.stack.push((0, 0.0));
        while let Some((node, bound)) = self.stack.pop() {
            if bound > best.1 {
                continue;
            }
            let n = node as usize;
            let d2 = self.dist2(n, &q);
            if d2 < best.1 || (d2 == best.1 && node < best.0) {
                best = (node, d2);
            }
            let a = self.axis[n] as usize;
            let diff = q[a] - self.points[n][a];
            let (near, far) = if diff < 0.0 {
                (self.left[n], self.right[n])
            } else {
                (self.right[n], self.left[n])
            };
            if far != NONE {
                self.stack.push((far, diff * diff));
            }
            if near != NONE {
                self.stack.push((near, bound));
            }
        }
        Some(best)
    }

    /// Appends to `out` the indices of all points within `radius` of `p` (inclusive), in
    /// ascending index order. `out` is cleared first.
    pub fn within(&mut self, p: &Point, radius: Real, out: &mut Vec<u32>) {
        out.clear();
        if self.points.is_empty() {
            return;
        }
        let q = [p.x, p.y, p.z];
        let r2 = radius * radius;
        self.stack.clear();
        self.stack.push((0, 0.0));
        while let Some((node, _)) = self.stack.pop() {
            let n = node as usize;
            if self.dist2(n, &q) <= r2 {
                out.push(node);
            }
            let a = self.axis[n] as usize;
            let diff = q[a] - self.points[n][a];
            let (near, far) = if diff < 0.0 {
                (self.left[n], self.right[n])
            } else {
                (self.right[n], self.left[n])
            };
            if far != NONE && diff * diff <= r2 {
                self.stack.push((far, 0.0));
            }
            if near != NONE {
                self.stack.push((near, 0.0));
            }
        }
        // Traversal order depends on the tree shape only, but sort so callers see a canonical
        // order (sort_unstable does not allocate).
        out.sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn matches_linear_scan(
            pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.0f64..1.2), 1..200),
            q in (-1.2f64..1.2, -1.2f64..1.2, -0.2f64..1.4),
            r in 0.0f64..0.8,
        ) {
            let mut t = KdTree::with_capacity(pts.len());
            let pts: Vec<Point> = pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect();
            for p in &pts { t.insert(p); }
            let q = Point::new(q.0, q.1, q.2);
            let (i, d2) = t.nearest(&q).unwrap();
            let (bi, bd2) = pts.iter().enumerate()
                .map(|(k, p)| (k as u32, (p - q).norm_squared()))
                .fold((u32::MAX, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b });
            prop_assert_eq!(i, bi);
            prop_assert_eq!(d2.to_bits(), bd2.to_bits());
            let mut out = Vec::new();
            t.within(&q, r, &mut out);
            let lin: Vec<u32> = pts.iter().enumerate()
                .filter(|(_, p)| (*p - q).norm_squared() <= r * r)
                .map(|(k, _)| k as u32).collect();
            prop_assert_eq!(out, lin);
        }
    }

    #[test]
    fn empty_tree() {
        let mut t = KdTree::with_capacity(4);
        assert!(t.nearest(&Point::origin()).is_none());
        let mut out = vec![7];
        t.within(&Point::origin(), 1.0, &mut out);
        assert!(out.is_empty());
    }
}
