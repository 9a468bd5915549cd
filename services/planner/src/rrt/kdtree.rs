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

/// One point and its children, packed for cache locality during queries.
#[derive(Debug, Clone, Copy)]
struct Node {
    p: [Real; 3],
    left: u32,
    right: u32,
    axis: u8,
}

/// The tree. Point `i` is the `i`-th inserted point.
#[derive(Debug, Clone)]
pub struct KdTree {
    nodes: Vec<Node>,
    stack: Vec<(u32, Real)>,
    heap: Vec<(Real, u32)>,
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
            nodes: Vec::with_capacity(capacity),
            stack: Vec::with_capacity(256),
            heap: Vec::with_capacity(64),
            root: NONE,
            size: Vec::with_capacity(capacity),
            path: Vec::with_capacity(256),
            perm: Vec::with_capacity(capacity),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tree is empty.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Removes every point, keeping the storage.
    pub fn clear(&mut self) {
        self.nodes.clear();
        self.root = NONE;
        self.size.clear();
    }

    /// Inserts `p`; its index is the previous [`Self::len`].
    pub fn insert(&mut self, p: &Point) -> u32 {
        let idx = self.nodes.len() as u32;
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
                let a = self.nodes[n].axis as usize;
                let go_left = q[a] < self.nodes[n].p[a];
                let child = if go_left {
                    self.nodes[n].left
                } else {
                    self.nodes[n].right
                };
                if child == NONE {
                    if go_left {
                        self.nodes[n].left = idx;
                    } else {
                        self.nodes[n].right = idx;
                    }
                    depth_axis = ((a + 1) % 3) as u8;
                    break;
                }
                node = child;
            }
        }
        self.nodes.push(Node {
            p: q,
            left: NONE,
            right: NONE,
            axis: depth_axis,
        });
        self.size.push(1);
        for &n in &self.path {
            self.size[n as usize] += 1;
        }
        let n = self.nodes.len();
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
            let (l, r) = (self.nodes[n as usize].left, self.nodes[n as usize].right);
            if l != NONE {
                self.stack.push((l, 0.0));
            }
            if r != NONE {
                self.stack.push((r, 0.0));
            }
        }
        let axis = self.nodes[top as usize].axis as usize;
        let new_top = self.build(&mut perm, axis);
        self.perm = perm;
        if i == 0 {
            self.root = new_top;
        } else {
            let parent = self.path[i - 1] as usize;
            if self.nodes[parent].left == top {
                self.nodes[parent].left = new_top;
            } else {
                self.nodes[parent].right = new_top;
            }
        }
    }

    fn build(&mut self, ids: &mut [u32], axis: usize) -> u32 {
        if ids.is_empty() {
            return NONE;
        }
        let mid = ids.len() / 2;
        {
            let pts = &self.nodes;
            ids.select_nth_unstable_by(mid, |&a, &b| {
                pts[a as usize].p[axis]
                    .total_cmp(&pts[b as usize].p[axis])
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
        self.nodes[n].axis = axis as u8;
        self.nodes[n].left = left;
        self.nodes[n].right = right;
        self.size[n] = ids.len() as u32;
        node
    }

    fn dist2(&self, i: usize, q: &[Real; 3]) -> Real {
        let p = &self.nodes[i].p;
        let dx = p[0] - q[0];
        let dy = p[1] - q[1];
        let dz = p[2] - q[2];
        dx * dx + dy * dy + dz * dz
    }

    /// The index of the point nearest to `p` and its squared distance (lower index on ties),
    /// or `None` for an empty tree.
    pub fn nearest(&mut self, p: &Point) -> Option<(u32, Real)> {
        if self.nodes.is_empty() {
            return None;
        }
        let q = [p.x, p.y, p.z];
        let mut best = (NONE, Real::INFINITY);
        self.stack.clear();
        self.stack.push((self.root, 0.0));
        // Depth first, near side first: walk down the near children without the stack, push
        // only the far ones (same visiting order as pushing both).
        while let Some((mut node, bound)) = self.stack.pop() {
            while node != NONE && bound <= best.1 {
                let n = node as usize;
                let d2 = self.dist2(n, &q);
                if d2 < best.1 || (d2 == best.1 && node < best.0) {
                    best = (node, d2);
                }
                let nd = &self.nodes[n];
                let a = nd.axis as usize;
                let diff = q[a] - nd.p[a];
                let (near, far) = if diff < 0.0 {
                    (nd.left, nd.right)
                } else {
                    (nd.right, nd.left)
                };
                if far != NONE {
                    self.stack.push((far, bound.max(diff * diff)));
                }
                node = near;
            }
        }
        Some(best)
    }

    /// Writes to `out` the indices of the `k` points nearest to `p`, nearest first (lower index
    /// on ties). `out` is cleared first; `dist2` receives the squared distances.
    pub fn k_nearest(&mut self, p: &Point, k: usize, out: &mut Vec<u32>, dist2: &mut Vec<Real>) {
        out.clear();
        dist2.clear();
        if self.nodes.is_empty() || k == 0 {
            return;
        }
        let q = [p.x, p.y, p.z];
        // A max-heap of the best k so far, ordered by (d2, index).
        let mut heap = std::mem::take(&mut self.heap);
        heap.clear();
        let worse = |a: (Real, u32), b: (Real, u32)| a.0 > b.0 || (a.0 == b.0 && a.1 > b.1);
        self.stack.clear();
        self.stack.push((self.root, 0.0));
        while let Some((mut node, bound)) = self.stack.pop() {
            while node != NONE {
                let full = heap.len() == k;
                if full && bound > heap[0].0 {
                    break;
                }
                let n = node as usize;
                let nd = self.nodes[n];
                let dx = nd.p[0] - q[0];
                let dy = nd.p[1] - q[1];
                let dz = nd.p[2] - q[2];
                let d2 = dx * dx + dy * dy + dz * dz;
                let item = (d2, node);
                if !full {
                    heap.push(item);
                    let mut i = heap.len() - 1;
                    while i > 0 {
                        let parent = (i - 1) / 2;
                        if worse(heap[i], heap[parent]) {
                            heap.swap(i, parent);
                            i = parent;
                        } else {
                            break;
                        }
                    }
                } else if worse(heap[0], item) {
                    heap[0] = item;
                    let len = heap.len();
                    let mut i = 0;
                    loop {
                        let (l, r) = (2 * i + 1, 2 * i + 2);
                        let mut top = i;
                        if l < len && worse(heap[l], heap[top]) {
                            top = l;
                        }
                        if r < len && worse(heap[r], heap[top]) {
                            top = r;
                        }
                        if top == i {
                            break;
                        }
                        heap.swap(i, top);
                        i = top;
                    }
                }
                let a = nd.axis as usize;
                let diff = q[a] - nd.p[a];
                let (near, far) = if diff < 0.0 {
                    (nd.left, nd.right)
                } else {
                    (nd.right, nd.left)
                };
                if far != NONE {
                    self.stack.push((far, bound.max(diff * diff)));
                }
                node = near;
            }
        }
        heap.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.extend(heap.iter().map(|h| h.1));
        dist2.extend(heap.iter().map(|h| h.0));
        self.heap = heap;
    }

    /// Appends to `out` the indices of all points within `radius` of `p` (inclusive), in
    /// ascending index order. `out` is cleared first.
    pub fn within(&mut self, p: &Point, radius: Real, out: &mut Vec<u32>) {
        out.clear();
        if self.nodes.is_empty() {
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
            let a = self.nodes[n].axis as usize;
            let diff = q[a] - self.nodes[n].p[a];
            let (near, far) = if diff < 0.0 {
                (self.nodes[n].left, self.nodes[n].right)
            } else {
                (self.nodes[n].right, self.nodes[n].left)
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
            stack.push((t.nodes[n as usize].left, d + 1));
            stack.push((t.nodes[n as usize].right, d + 1));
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
