//! An incremental, bucketed 3-D k-d tree over points, for RRT*'s nearest-neighbour, k-nearest
//! and radius queries.
//!
//! Contract:
//! - Points are inserted one by one (never removed); point `i` is the `i`-th inserted.
//! - Every answer is exact and a function of the inserted points only, never of the tree's
//!   shape: `nearest` returns the lowest index among the closest points, `k_nearest` the `k`
//!   smallest `(squared distance, index)` pairs in that order (`k_nearest_unsorted` the same
//!   pairs in an order fixed by the inserted points), `within` every point at most
//!   `radius` away in ascending index order. Squared distances are computed as
//!   `dx*dx + dy*dy + dz*dz` with `d = point - query`, so they are bit for bit those of a linear
//!   scan with that formula.
//! - Leaves hold up to [`BUCKET`] points in structure-of-arrays form (one pass computes a whole
//!   leaf's distances). A full leaf splits at the median of its widest axis. Inner nodes keep
//!   `left <= split <= right`, so the distance from the query to a far side is a true lower
//!   bound; it is tracked per axis (Arya and Mount's incremental distance), summed in the same
//!   order as a point's, so that pruning never drops a point that floating point would rank
//!   among the answers. Each leaf also keeps its points' bounding box, tested the same way
//!   before its points are.
//! - k-nearest keeps a bounded max-heap of `(distance bits << 32 | index)` keys: for
//!   non-negative floats the bit order is the numeric order, so one integer comparison ranks
//!   by distance, then index.
//! - RRT* grows outwards from its root: the insertion order is spatially coherent and a plain
//!   insert-only tree would degenerate into chains. So an insertion that lands deeper than
//!   `log_{1/alpha}(n)` (alpha = 2/3) rebuilds, balanced, the lowest ancestor whose child holds
//!   more than alpha of its points (scapegoat rule, Galperin and Rivest): depth stays O(log n).
//! - All storage is reserved in [`KdTree::with_capacity`] and freed nodes are reused, so neither
//!   inserting, splitting, rebuilding nor querying allocates while the tree stays within its
//!   capacity (and `k` within 64).

use crate::math::{Point, Real};

/// Points per leaf.
pub const BUCKET: usize = 16;
const NONE: u32 = u32::MAX;
/// Marks a node reference as a leaf index.
const LEAF: u32 = 1 << 31;
/// Scapegoat weight balance.
const ALPHA: Real = 2.0 / 3.0;
/// `k` up to which `k_nearest` does not allocate.
const K_RESERVED: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Inner {
    split: Real,
    left: u32,
    right: u32,
    /// Points in the subtree.
    size: u32,
    axis: u8,
}

impl Inner {
    /// The split axis, `q`'s signed offset from the split plane along it, and the child on
    /// `q`'s side of the plane and the other one (as insertion descends: below the split goes
    /// left). The one descent step of every query.
    #[inline]
    fn sides(&self, q: &[Real; 3]) -> (usize, Real, u32, u32) {
        let a = self.axis as usize;
        let diff = q[a] - self.split;
        if diff < 0.0 {
            (a, diff, self.left, self.right)
        } else {
            (a, diff, self.right, self.left)
        }
    }
}

#[derive(Debug, Clone)]
struct Leaf {
    x: [Real; BUCKET],
    y: [Real; BUCKET],
    z: [Real; BUCKET],
    id: [u32; BUCKET],
    len: u32,
    /// Bounding box of the points held (empty: +inf / -inf).
    lo: [Real; 3],
    hi: [Real; 3],
}

impl Leaf {
    const EMPTY: Leaf = Leaf {
        x: [0.0; BUCKET],
        y: [0.0; BUCKET],
        z: [0.0; BUCKET],
        id: [NONE; BUCKET],
        len: 0,
        lo: [Real::INFINITY; 3],
        hi: [Real::NEG_INFINITY; 3],
    };

    fn reset(&mut self) {
        self.len = 0;
        self.lo = [Real::INFINITY; 3];
        self.hi = [Real::NEG_INFINITY; 3];
    }

    fn push(&mut self, id: u32, p: &[Real; 3]) {
        let i = self.len as usize;
        self.x[i] = p[0];
        self.y[i] = p[1];
        self.z[i] = p[2];
        self.id[i] = id;
        self.len += 1;
        for (a, &c) in p.iter().enumerate() {
            self.lo[a] = self.lo[a].min(c);
            self.hi[a] = self.hi[a].max(c);
        }
    }

    /// A lower bound on the squared distance from `q` to any point held, never above the
    /// value [`Self::dist2`] computes for one (per-axis gaps are rounded no larger than the
    /// differences, and summed in the same order).
    #[inline]
    fn box_dist2(&self, q: &[Real; 3]) -> Real {
        let mut g = [0.0; 3];
        for a in 0..3 {
            if q[a] < self.lo[a] {
                g[a] = self.lo[a] - q[a];
            } else if q[a] > self.hi[a] {
                g[a] = q[a] - self.hi[a];
            }
        }
        g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
    }

    /// Squared distances from `q` to every slot (slots past `len` hold garbage).
    #[inline]
    fn dist2(&self, q: &[Real; 3]) -> [Real; BUCKET] {
        let mut d2 = [0.0; BUCKET];
        for (i, d) in d2.iter_mut().enumerate() {
            let dx = self.x[i] - q[0];
            let dy = self.y[i] - q[1];
            let dz = self.z[i] - q[2];
            *d = dx * dx + dy * dy + dz * dz;
        }
        d2
    }
}

/// The tree.
#[derive(Debug, Clone)]
pub struct KdTree {
    pts: Vec<[Real; 3]>,
    inner: Vec<Inner>,
    leaves: Vec<Leaf>,
    free_inner: Vec<u32>,
    free_leaves: Vec<u32>,
    /// A node reference (`LEAF | leaf` or an inner index), `NONE` when empty.
    root: u32,
    /// Inner nodes on the last insertion's path.
    path: Vec<u32>,
    /// Scratch: point ids of a split or rebuild; node references to free.
    perm: Vec<u32>,
    stack: Vec<u32>,
    /// Scratch: the far sides still to visit in a query.
    qstack: Vec<(u32, [Real; 3], Real)>,
    /// Scratch: k-nearest candidates.
    best: Vec<u128>,
}

/// The k-nearest search's best so far: a max-heap during the search, sorted at the end. Keys
/// are `(bits of the squared distance) << 32 | index`: for non-negative floats the bit order is
/// the numeric order, so one integer comparison orders by distance, then index.
struct Candidates {
    buf: Vec<u128>,
    /// The `k`-th squared distance once `k` are held, else infinity.
    tau: Real,
}

impl Candidates {
    /// Offers a point; kept if among the `k` best so far. `buf` is a max-heap while
    /// searching (O(log k) per kept point; most offers are refused by the `tau` test first).
    #[inline]
    fn offer(&mut self, k: usize, d2: Real, id: u32) {
        let key = ((d2.to_bits() as u128) << 32) | id as u128;
        let heap = &mut self.buf;
        if heap.len() < k {
            heap.push(key);
            let mut i = heap.len() - 1;
            while i > 0 {
                let parent = (i - 1) / 2;
                if heap[parent] >= key {
                    break;
                }
                heap[i] = heap[parent];
                i = parent;
            }
            heap[i] = key;
            if heap.len() == k {
                self.tau = Real::from_bits((heap[0] >> 32) as u64);
            }
            return;
        }
        if key >= heap[0] {
            return;
        }
        // Replace the root and sift down (each child read once).
        let h = heap.as_mut_slice();
        let len = h.len();
        let mut i = 0;
        loop {
            let l = 2 * i + 1;
            if l >= len {
                break;
            }
            let (cv, c) = match h.get(l + 1) {
                Some(&rv) if rv > h[l] => (rv, l + 1),
                _ => (h[l], l),
            };
            if cv <= key {
                break;
            }
            h[i] = cv;
            i = c;
        }
        h[i] = key;
        self.tau = Real::from_bits((heap[0] >> 32) as u64);
    }
}

fn is_leaf(r: u32) -> bool {
    r & LEAF != 0
}

impl KdTree {
    /// An empty tree with room for `capacity` points.
    pub fn with_capacity(capacity: usize) -> Self {
        // Every leaf but a lone root holds at least BUCKET / 2 points (splits halve full
        // leaves, rebuilds halve sets larger than BUCKET), and there is one inner node fewer.
        let nodes = 2 * capacity / BUCKET + 2;
        KdTree {
            pts: Vec::with_capacity(capacity),
            inner: Vec::with_capacity(nodes),
            leaves: Vec::with_capacity(nodes),
            free_inner: Vec::with_capacity(nodes),
            free_leaves: Vec::with_capacity(nodes),
            root: NONE,
            path: Vec::with_capacity(64),
            perm: Vec::with_capacity(capacity.max(BUCKET + 1)),
            stack: Vec::with_capacity(nodes),
            qstack: Vec::with_capacity(64),
            best: Vec::with_capacity(K_RESERVED),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the tree is empty.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// Removes every point, keeping the storage.
    pub fn clear(&mut self) {
        self.pts.clear();
        self.inner.clear();
        self.leaves.clear();
        self.free_inner.clear();
        self.free_leaves.clear();
        self.root = NONE;
    }

    fn alloc_leaf(&mut self) -> u32 {
        if let Some(l) = self.free_leaves.pop() {
            self.leaves[l as usize].reset();
            l
        } else {
            self.leaves.push(Leaf::EMPTY);
            (self.leaves.len() - 1) as u32
        }
    }

    fn alloc_inner(&mut self, node: Inner) -> u32 {
        if let Some(i) = self.free_inner.pop() {
            self.inner[i as usize] = node;
            i
        } else {
            self.inner.push(node);
            (self.inner.len() - 1) as u32
        }
    }

    fn size_of(&self, r: u32) -> u32 {
        if is_leaf(r) {
            self.leaves[(r & !LEAF) as usize].len
        } else {
            self.inner[r as usize].size
        }
    }

    /// Makes `parent` (an inner node, or the root when `None`) point to `new` instead of `old`.
    fn replace_child(&mut self, parent: Option<u32>, old: u32, new: u32) {
        match parent {
            None => self.root = new,
            Some(p) => {
                let n = &mut self.inner[p as usize];
                if n.left == old {
                    n.left = new;
                } else {
                    n.right = new;
                }
            }
        }
    }

    /// The axis along which the points `ids` spread most (lowest axis on ties).
    fn widest_axis(&self, ids: &[u32]) -> usize {
        let mut lo = [Real::INFINITY; 3];
        let mut hi = [Real::NEG_INFINITY; 3];
        for &i in ids {
            let p = &self.pts[i as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let spread = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        let mut axis = 0;
        for a in 1..3 {
            if spread[a] > spread[axis] {
                axis = a;
            }
        }
        axis
    }

    /// Inserts `p`; its index is the previous [`Self::len`].
    pub fn insert(&mut self, p: &Point) -> u32 {
        let idx = self.pts.len() as u32;
        let q = [p.x, p.y, p.z];
        self.pts.push(q);
        if self.root == NONE {
            let l = self.alloc_leaf();
            self.leaves[l as usize].push(idx, &q);
            self.root = l | LEAF;
            return idx;
        }
        self.path.clear();
        let mut r = self.root;
        while !is_leaf(r) {
            self.path.push(r);
            let n = &mut self.inner[r as usize];
            n.size += 1;
            r = if q[n.axis as usize] < n.split {
                n.left
            } else {
                n.right
            };
        }
        let l = (r & !LEAF) as usize;
        if (self.leaves[l].len as usize) < BUCKET {
            self.leaves[l].push(idx, &q);
        } else {
            self.split_leaf(r, idx);
        }
        let n = self.pts.len() as Real;
        let limit = (n.ln() / (1.0 / ALPHA).ln()).floor() as usize;
        if self.path.len() > limit {
            self.rebalance(idx);
        }
        idx
    }

    /// Splits the full leaf `r` with the new point `idx` into two leaves under a new inner
    /// node, which is appended to `path`.
    fn split_leaf(&mut self, r: u32, idx: u32) {
        let l = (r & !LEAF) as usize;
        let mut perm = std::mem::take(&mut self.perm);
        perm.clear();
        perm.extend_from_slice(&self.leaves[l].id[..BUCKET]);
        perm.push(idx);
        let axis = self.widest_axis(&perm);
        {
            let pts = &self.pts;
            perm.sort_unstable_by(|&a, &b| {
                pts[a as usize][axis]
                    .total_cmp(&pts[b as usize][axis])
                    .then(a.cmp(&b))
            });
        }
        let mid = perm.len() / 2;
        let split = self.pts[perm[mid] as usize][axis];
        self.leaves[l].reset();
        for &i in &perm[..mid] {
            let pt = self.pts[i as usize];
            self.leaves[l].push(i, &pt);
        }
        let right = self.alloc_leaf();
        for &i in &perm[mid..] {
            let pt = self.pts[i as usize];
            self.leaves[right as usize].push(i, &pt);
        }
        self.perm = perm;
        let node = self.alloc_inner(Inner {
            split,
            left: r,
            right: right | LEAF,
            size: (BUCKET + 1) as u32,
            axis: axis as u8,
        });
        self.replace_child(self.path.last().copied(), r, node);
        self.path.push(node);
    }

    /// After an over-deep insertion of `idx`: rebuilds the lowest ancestor on `path` whose
    /// child towards `idx` holds more than `ALPHA` of its points.
    fn rebalance(&mut self, idx: u32) {
        let q = self.pts[idx as usize];
        for i in (0..self.path.len()).rev() {
            let node = self.inner[self.path[i] as usize];
            let child = if q[node.axis as usize] < node.split {
                node.left
            } else {
                node.right
            };
            if self.size_of(child) as Real > ALPHA * node.size as Real {
                let parent = if i == 0 { None } else { Some(self.path[i - 1]) };
                self.rebuild(parent, self.path[i]);
                return;
            }
        }
    }

    /// Rebuilds the subtree `top` (child of `parent`, or the root) balanced.
    fn rebuild(&mut self, parent: Option<u32>, top: u32) {
        let mut perm = std::mem::take(&mut self.perm);
        perm.clear();
        self.stack.clear();
        self.stack.push(top);
        while let Some(r) = self.stack.pop() {
            if is_leaf(r) {
                let l = r & !LEAF;
                let leaf = &self.leaves[l as usize];
                perm.extend_from_slice(&leaf.id[..leaf.len as usize]);
                self.free_leaves.push(l);
            } else {
                let n = self.inner[r as usize];
                self.stack.push(n.right);
                self.stack.push(n.left);
                self.free_inner.push(r);
            }
        }
        let new_top = self.build(&mut perm);
        self.perm = perm;
        self.replace_child(parent, top, new_top);
    }

    fn build(&mut self, ids: &mut [u32]) -> u32 {
        if ids.len() <= BUCKET {
            let l = self.alloc_leaf();
            for &i in ids.iter() {
                let pt = self.pts[i as usize];
                self.leaves[l as usize].push(i, &pt);
            }
            return l | LEAF;
        }
        let axis = self.widest_axis(ids);
        let mid = ids.len() / 2;
        {
            let pts = &self.pts;
            ids.select_nth_unstable_by(mid, |&a, &b| {
                pts[a as usize][axis]
                    .total_cmp(&pts[b as usize][axis])
                    .then(a.cmp(&b))
            });
        }
        let split = self.pts[ids[mid] as usize][axis];
        let size = ids.len() as u32;
        let (lo, hi) = ids.split_at_mut(mid);
        let left = self.build(lo);
        let right = self.build(hi);
        self.alloc_inner(Inner {
            split,
            left,
            right,
            size,
            axis: axis as u8,
        })
    }

    /// The index of the point nearest to `p` and its squared distance (lower index on ties),
    /// or `None` for an empty tree.
    pub fn nearest(&mut self, p: &Point) -> Option<(u32, Real)> {
        if self.root == NONE {
            return None;
        }
        let q = [p.x, p.y, p.z];
        let mut best = (NONE, Real::INFINITY);
        let mut off = [0.0; 3];
        self.nearest_in(self.root, &q, &mut off, &mut best);
        Some(best)
    }

    fn nearest_in(&self, r: u32, q: &[Real; 3], off: &mut [Real; 3], best: &mut (u32, Real)) {
        if is_leaf(r) {
            let leaf = &self.leaves[(r & !LEAF) as usize];
            if leaf.box_dist2(q) > best.1 {
                return;
            }
            let d2 = leaf.dist2(q);
            for (i, &d) in d2.iter().enumerate().take(leaf.len as usize) {
                let id = leaf.id[i];
                if d < best.1 || (d == best.1 && id < best.0) {
                    *best = (id, d);
                }
            }
            return;
        }
        let (a, diff, near, far) = self.inner[r as usize].sides(q);
        self.nearest_in(near, q, off, best);
        let old = off[a];
        off[a] = diff * diff;
        // Same summation order as a point's squared distance: never above it.
        if off[0] + off[1] + off[2] <= best.1 {
            self.nearest_in(far, q, off, best);
        }
        off[a] = old;
    }

    /// Writes to `out` the indices of the `k` points nearest to `p`, nearest first (lower index
    /// on ties). `out` is cleared first; `dist2` receives the squared distances.
    pub fn k_nearest(&mut self, p: &Point, k: usize, out: &mut Vec<u32>, dist2: &mut Vec<Real>) {
        self.k_nearest_search(p, k);
        self.best.sort_unstable();
        self.emit(out, dist2);
    }

    /// The same set as [`Self::k_nearest`] without its final sort: in an order that is a
    /// function of the inserted points and `p` only (deterministic), but not by distance.
    pub fn k_nearest_unsorted(
        &mut self,
        p: &Point,
        k: usize,
        out: &mut Vec<u32>,
        dist2: &mut Vec<Real>,
    ) {
        self.k_nearest_search(p, k);
        self.emit(out, dist2);
    }

    fn emit(&self, out: &mut Vec<u32>, dist2: &mut Vec<Real>) {
        out.clear();
        dist2.clear();
        out.extend(self.best.iter().map(|&b| b as u32));
        dist2.extend(self.best.iter().map(|&b| Real::from_bits((b >> 32) as u64)));
    }

    /// Leaves the `k` best keys in `self.best` (heap order).
    fn k_nearest_search(&mut self, p: &Point, k: usize) {
        self.best.clear();
        if self.root == NONE || k == 0 {
            return;
        }
        let q = [p.x, p.y, p.z];
        let mut cand = Candidates {
            buf: std::mem::take(&mut self.best),
            tau: Real::INFINITY,
        };
        let mut stack = std::mem::take(&mut self.qstack);
        self.k_nearest_in(&q, k, &mut cand, &mut stack);
        self.qstack = stack;
        self.best = cand.buf;
    }

    /// Depth first, near side first, far sides kept on an explicit stack with their per-axis
    /// offsets (re-tested when popped, since `tau` only shrinks).
    fn k_nearest_in(
        &self,
        q: &[Real; 3],
        k: usize,
        cand: &mut Candidates,
        stack: &mut Vec<(u32, [Real; 3], Real)>,
    ) {
        stack.clear();
        let mut node = self.root;
        let mut off = [0.0; 3];
        loop {
            while !is_leaf(node) {
                let (a, diff, near, far) = self.inner[node as usize].sides(q);
                let mut far_off = off;
                far_off[a] = diff * diff;
                // Same summation order as a point's squared distance: never above it.
                let bound = far_off[0] + far_off[1] + far_off[2];
                if bound <= cand.tau {
                    stack.push((far, far_off, bound));
                }
                node = near;
            }
            let leaf = &self.leaves[(node & !LEAF) as usize];
            if leaf.box_dist2(q) <= cand.tau {
                let d2 = leaf.dist2(q);
                for (i, &d) in d2.iter().enumerate().take(leaf.len as usize) {
                    if d <= cand.tau {
                        cand.offer(k, d, leaf.id[i]);
                    }
                }
            }
            loop {
                let Some((f, f_off, bound)) = stack.pop() else {
                    return;
                };
                if bound <= cand.tau {
                    node = f;
                    off = f_off;
                    break;
                }
            }
        }
    }

    /// Appends to `out` the indices of all points within `radius` of `p` (inclusive), in
    /// ascending index order. `out` is cleared first.
    pub fn within(&mut self, p: &Point, radius: Real, out: &mut Vec<u32>) {
        out.clear();
        if self.root == NONE {
            return;
        }
        let q = [p.x, p.y, p.z];
        let mut off = [0.0; 3];
        self.within_in(self.root, &q, &mut off, radius * radius, out);
        // Traversal order depends on the tree's shape: sort so callers see a canonical order
        // (sort_unstable does not allocate).
        out.sort_unstable();
    }

    fn within_in(&self, r: u32, q: &[Real; 3], off: &mut [Real; 3], r2: Real, out: &mut Vec<u32>) {
        if is_leaf(r) {
            let leaf = &self.leaves[(r & !LEAF) as usize];
            if leaf.box_dist2(q) > r2 {
                return;
            }
            let d2 = leaf.dist2(q);
            for (i, &d) in d2.iter().enumerate().take(leaf.len as usize) {
                if d <= r2 {
                    out.push(leaf.id[i]);
                }
            }
            return;
        }
        let (a, diff, near, far) = self.inner[r as usize].sides(q);
        self.within_in(near, q, off, r2, out);
        let old = off[a];
        off[a] = diff * diff;
        if off[0] + off[1] + off[2] <= r2 {
            self.within_in(far, q, off, r2, out);
        }
        off[a] = old;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn d2(p: &Point, q: &Point) -> Real {
        let dx = p.x - q.x;
        let dy = p.y - q.y;
        let dz = p.z - q.z;
        dx * dx + dy * dy + dz * dz
    }

    fn check_against_scan(pts: &[Point], t: &mut KdTree, q: &Point, r: Real, k: usize) {
        let (i, nd2) = t.nearest(q).unwrap();
        let (bi, bd2) = pts
            .iter()
            .enumerate()
            .map(|(k, p)| (k as u32, d2(p, q)))
            .fold(
                (u32::MAX, f64::INFINITY),
                |b, c| if c.1 < b.1 { c } else { b },
            );
        assert_eq!(i, bi);
        assert_eq!(nd2.to_bits(), bd2.to_bits());
        let mut out = Vec::new();
        t.within(q, r, &mut out);
        let lin: Vec<u32> = pts
            .iter()
            .enumerate()
            .filter(|(_, p)| d2(p, q) <= r * r)
            .map(|(k, _)| k as u32)
            .collect();
        assert_eq!(out, lin);
        let (mut kn, mut kd2) = (Vec::new(), Vec::new());
        t.k_nearest(q, k, &mut kn, &mut kd2);
        let mut all: Vec<(f64, u32)> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (d2(p, q), i as u32))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let want: Vec<u32> = all.iter().take(k).map(|x| x.1).collect();
        let want_d2: Vec<u64> = all.iter().take(k).map(|x| x.0.to_bits()).collect();
        assert_eq!(kn, want);
        assert_eq!(kd2.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), want_d2);
        // The unsorted variant: the same (index, distance) pairs in some order.
        let (mut un, mut ud2) = (Vec::new(), Vec::new());
        t.k_nearest_unsorted(q, k, &mut un, &mut ud2);
        let mut pairs: Vec<(u64, u32)> = ud2.iter().map(|d| d.to_bits()).zip(un).collect();
        pairs.sort_unstable();
        let want_pairs: Vec<(u64, u32)> = want_d2.iter().copied().zip(want).collect();
        assert_eq!(pairs, want_pairs);
    }

    proptest! {
        #[test]
        fn matches_linear_scan(
            pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.0f64..1.2), 1..700),
            q in (-1.2f64..1.2, -1.2f64..1.2, -0.2f64..1.4),
            r in 0.0f64..0.8,
            k in 0usize..60,
            order in 0u8..3,
        ) {
            let mut pts: Vec<Point> = pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect();
            match order {
                // Coherent insertion, as RRT* growth: forces chains and rebuilds.
                1 => pts.sort_by(|a, b| (a.x + a.y).total_cmp(&(b.x + b.y))),
                // Coarse lattice: many equal coordinates and equal distances (ties).
                2 => for p in &mut pts {
                    *p = Point::new((p.x * 4.0).round() / 4.0, (p.y * 4.0).round() / 4.0, 0.5);
                },
                _ => {}
            }
            let mut t = KdTree::with_capacity(pts.len());
            for p in &pts { t.insert(p); }
            let q = Point::new(q.0, q.1, q.2);
            check_against_scan(&pts, &mut t, &q, r, k);
            // A query on a stored point: a zero distance and its ties.
            check_against_scan(&pts, &mut t, &pts[pts.len() / 2], r, k);
        }
    }

    fn max_depth(t: &KdTree) -> usize {
        let mut best = 0;
        let mut stack = vec![(t.root, 0usize)];
        while let Some((r, d)) = stack.pop() {
            if is_leaf(r) {
                best = best.max(d);
            } else {
                let n = t.inner[r as usize];
                stack.push((n.left, d + 1));
                stack.push((n.right, d + 1));
            }
        }
        best
    }

    fn count_points(t: &KdTree) -> usize {
        let mut total = 0;
        let mut stack = vec![t.root];
        while let Some(r) = stack.pop() {
            if is_leaf(r) {
                total += t.leaves[(r & !LEAF) as usize].len as usize;
            } else {
                let n = t.inner[r as usize];
                assert_eq!(
                    n.size,
                    t.size_of(n.left) + t.size_of(n.right),
                    "subtree sizes"
                );
                stack.push(n.left);
                stack.push(n.right);
            }
        }
        total
    }

    #[test]
    fn coherent_insertion_stays_shallow_and_within_capacity() {
        let n = 5000;
        // A spiral walked outwards, like a tree growing from its root, and a straight line
        // (sorted keys: the worst case for an unbalanced tree).
        let spiral = (0..n).map(|i| {
            let a = i as f64 * 0.01;
            Point::new(a.cos() * a * 0.01, a.sin() * a * 0.01, a * 0.001)
        });
        let line = (0..n).map(|i| Point::new(i as f64 * 1e-3, 0.0, 0.0));
        for pts in [spiral.collect::<Vec<_>>(), line.collect()] {
            let mut t = KdTree::with_capacity(n);
            let caps = (t.inner.capacity(), t.leaves.capacity(), t.perm.capacity());
            for p in &pts {
                t.insert(p);
            }
            let bound = ((n as f64).ln() / (1.0 / ALPHA).ln()).floor() as usize + 1;
            assert!(max_depth(&t) <= bound, "{} > {bound}", max_depth(&t));
            assert_eq!(count_points(&t), n);
            // No storage grew: the loop never allocated.
            assert_eq!(
                (t.inner.capacity(), t.leaves.capacity(), t.perm.capacity()),
                caps
            );
        }
    }

    #[test]
    fn identical_points_split_and_answer() {
        let pts = vec![Point::new(0.1, 0.2, 0.3); 100];
        let mut t = KdTree::with_capacity(pts.len());
        for p in &pts {
            t.insert(p);
        }
        assert_eq!(count_points(&t), 100);
        check_against_scan(&pts, &mut t, &Point::new(0.1, 0.2, 0.3), 0.0, 40);
        check_against_scan(&pts, &mut t, &Point::new(0.0, 0.0, 0.0), 0.5, 7);
    }

    #[test]
    fn empty_tree() {
        let mut t = KdTree::with_capacity(4);
        assert!(t.nearest(&Point::origin()).is_none());
        let mut out = vec![7];
        t.within(&Point::origin(), 1.0, &mut out);
        assert!(out.is_empty());
        let (mut kn, mut kd) = (vec![1], vec![1.0]);
        t.k_nearest(&Point::origin(), 3, &mut kn, &mut kd);
        assert!(kn.is_empty() && kd.is_empty());
    }
}
