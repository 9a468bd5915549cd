//! An incremental 3-D k-d tree over points, for RRT*'s nearest-neighbour and radius queries.
//!
//! Points are inserted one by one (never removed). RRT* grows outwards from its root, so the
//! insertion order is spatially coherent and a plain insert-only tree degenerates into chains
//! (like a binary search tree fed sorted keys). So the tree is kept balanced the scapegoat way
//! (Galperin and Rivest): when an insertion lands deeper than `2 log2(n) + 2`, the lowest
//! ancestor whose child holds more than 70% of its subtree is rebuilt with median splits
//! (deterministic `(coordinate, index)` order): amortised O(log^2 n) per insertion, depth
//! O(log n). All storage is reserved up front for the given capacity and queries
//! use a reusable stack, so neither inserting, rebuilding nor querying allocates while the tree
//! stays within its capacity. Ties are broken by the lower index, so every answer is a function
//! of the inserted points only.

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
    root: u32,
    size: Vec<u32>,
    path: Vec<u32>,
    perm: Vec<u32>,
}

/// Weight balance of the scapegoat rule: a child may hold at most this share of its parent's
/// subtree before an over-deep insertion rebuilds it.
const ALPHA: Real = 0.7;

impl KdTree {
    /// An empty tree with room for `capacity` points.
    pub fn with_capacity(capacity: usize) -> Self {
        KdTree {
            points: Vec::with_capacity(capacity),
            left: Vec::with_capacity(capacity),
            right: Vec::with_capacity(capacity),
            axis: Vec::with_capacity(capacity),
            stack: Vec::with_capacity(256),
            root: NONE,
            size: Vec::with_capacity(capacity),
            path: Vec::with_capacity(256),
            perm: Vec::with_capacity(capacity),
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
        self.root = NONE;
        self.size.clear();
    }

    /// Inserts `p`; its index is the previous [`Self::len`].
    pub fn insert(&mut self, p: &Point) -> u32 {
        let idx = self.points.len() as u32;
        let q = [p.x, p.y, p.z];
        let mut depth_axis = 0u8;
        self.path.clear();
        if self.root == NONE {
            self.root = idx;
        } else {
            let mut node = self.root;
            loop {
                self.path.push(node);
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
        self.size.push(1);
        for &n in &self.path {
            self.size[n as usize] += 1;
        }
        let n = self.points.len();
        // Scapegoat rule: too deep means some ancestor is alpha-unbalanced; rebuild the lowest
        // such subtree.
        let limit = 2 * (usize::BITS - n.leading_zeros()) as usize + 2;
        if self.path.len() > limit {
            let mut child = idx;
            for i in (0..self.path.len()).rev() {
                let node = self.path[i];
                if self.size[child as usize] as Real > ALPHA * self.size[node as usize] as Real {
                    self.rebuild_subtree(i);
                    break;
                }
                child = node;
            }
        }
        idx
    }

    /// Rebuilds, balanced, the subtree rooted at `self.path[i]` (indices unchanged).
    fn rebuild_subtree(&mut self, i: usize) {
        let top = self.path[i];
        let mut perm = std::mem::take(&mut self.perm);
        perm.clear();
        self.stack.clear();
        self.stack.push((top, 0.0));
        while let Some((n, _)) = self.stack.pop() {
            perm.push(n);
            let (l, r) = (self.left[n as usize], self.right[n as usize]);
            if l != NONE {
                self.stack.push((l, 0.0));
            }
            if r != NONE {
                self.stack.push((r, 0.0));
            }
        }
        let axis = self.axis[top as usize] as usize;
        let new_top = self.build(&mut perm, axis);
        self.perm = perm;
        if i == 0 {
            self.root = new_top;
        } else {
            let parent = self.path[i - 1] as usize;
            if self.left[parent] == top {
                self.left[parent] = new_top;
            } else {
                self.right[parent] = new_top;
            }
        }
    }

    fn build(&mut self, ids: &mut [u32], axis: usize) -> u32 {
        if ids.is_empty() {
            return NONE;
        }
        let mid = ids.len() / 2;
        {
            let pts = &self.points;
            ids.select_nth_unstable_by(mid, |&a, &b| {
                pts[a as usize][axis]
                    .total_cmp(&pts[b as usize][axis])
                    .then(a.cmp(&b))
            });
        }
        let node = ids[mid];
        let next = (axis + 1) % 3;
        let (lo, rest) = ids.split_at_mut(mid);
        let hi = &mut rest[1..];
        let left = self.build(lo, next);
        let right = self.build(hi, next);
        let n = node as usize;
        self.axis[n] = axis as u8;
        self.left[n] = left;
        self.right[n] = right;
        self.size[n] = ids.len() as u32;
        node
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
        self.stack.push((self.root, 0.0));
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

    /// Writes to `out` the indices of the `k` points nearest to `p`, nearest first (lower index
    /// on ties). `out` is cleared first; `dist2` receives the squared distances.
    pub fn k_nearest(&mut self, p: &Point, k: usize, out: &mut Vec<u32>, dist2: &mut Vec<Real>) {
        out.clear();
        dist2.clear();
        if self.points.is_empty() || k == 0 {
            return;
        }
        let q = [p.x, p.y, p.z];
        self.stack.clear();
        self.stack.push((self.root, 0.0));
        while let Some((node, bound)) = self.stack.pop() {
            let full = out.len() == k;
            if full && bound > dist2[k - 1] {
                continue;
            }
            let n = node as usize;
            let d2 = self.dist2(n, &q);
            if !full || d2 < dist2[k - 1] || (d2 == dist2[k - 1] && node < out[k - 1]) {
                // Insertion into the sorted (d2, index) list.
                let mut pos = out.len();
                while pos > 0
                    && (dist2[pos - 1] > d2 || (dist2[pos - 1] == d2 && out[pos - 1] > node))
                {
                    pos -= 1;
                }
                if full {
                    out.pop();
                    dist2.pop();
                }
                out.insert(pos, node);
                dist2.insert(pos, d2);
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
        self.stack.push((self.root, 0.0));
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
            pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.0f64..1.2), 1..400),
            q in (-1.2f64..1.2, -1.2f64..1.2, -0.2f64..1.4),
            r in 0.0f64..0.8,
            sorted in proptest::bool::ANY,
        ) {
            let mut t = KdTree::with_capacity(pts.len());
            let mut pts: Vec<Point> = pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect();
            if sorted {
                // Coherent insertion order, as RRT* growth: forces chains and rebuilds.
                pts.sort_by(|a, b| (a.x + a.y).total_cmp(&(b.x + b.y)));
            }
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
            let k = (r * 20.0) as usize;
            let mut kn = Vec::new();
            let mut kd2 = Vec::new();
            t.k_nearest(&q, k, &mut kn, &mut kd2);
            let mut all: Vec<(f64, u32)> = pts.iter().enumerate()
                .map(|(i, p)| ((p - q).norm_squared(), i as u32)).collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want: Vec<u32> = all.iter().take(k).map(|x| x.1).collect();
            prop_assert_eq!(kn, want);
        }
    }

    fn max_depth(t: &KdTree) -> usize {
        let mut best = 0;
        let mut stack = vec![(t.root, 1usize)];
        while let Some((n, d)) = stack.pop() {
            if n == NONE {
                continue;
            }
            best = best.max(d);
            stack.push((t.left[n as usize], d + 1));
            stack.push((t.right[n as usize], d + 1));
        }
        best
    }

    #[test]
    fn coherent_insertion_stays_shallow() {
        // A spiral walked outwards, like a tree growing from its root.
        let n = 5000;
        let mut t = KdTree::with_capacity(n);
        for i in 0..n {
            let a = i as f64 * 0.01;
            t.insert(&Point::new(
                a.cos() * a * 0.01,
                a.sin() * a * 0.01,
                a * 0.001,
            ));
        }
        let bound = 2 * (usize::BITS - n.leading_zeros()) as usize + 3;
        assert!(max_depth(&t) <= bound, "{} > {bound}", max_depth(&t));
        assert_eq!(t.size[t.root as usize] as usize, n);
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
