//! Seeded RRT* for the tool point in 3-D, with a bounded step API.
//!
//! Contract:
//! - One [`RrtStar`] plans one leg (start -> goal) in a [`PreparedScene`]; [`LegsPlanner`]
//!   chains legs through via points. The random stream is passed in by the caller, so the tree
//!   after `n` iterations is a function of (scene, start, goal, config, stream, n) only.
//! - One iteration draws one sample: goal with probability `goal_bias`, otherwise uniform in the
//!   bounds, or (once a solution exists and `informed` is set) uniform in the prolate spheroid of
//!   points that could still shorten it, intersected with the bounds. It extends the nearest node
//!   (k-d tree, [`kdtree`]) by at most `step_m`, picks the cheapest collision-free parent among
//!   its `k = 1.1 (e + e/3) ln n` nearest nodes (or, with `k_nearest` off, those within the RRT*
//!   radius `min(step_m, gamma (ln n / n)^(1/3))`; Karaman and Frazzoli, constants as OMPL's
//!   RRTstar with its rewire factor 1.1) and rewires them through the new node.
//! - Neighbours are ranked by (distance, index) (radius variant: by index): equal-cost parents
//!   and the rewiring order follow that rank, never the order the index happens to return
//!   them in. Parents are collision-checked lazily, cheapest first, until one is free.
//! - Segment validity is exact ([`PreparedScene::segment_free`]), never point sampling.
//! - [`RrtStar::grow`] runs at most `iterations` iterations and checks the cooperative stop flag
//!   every [`RrtConfig::stop_check_every`] iterations; it returns how many ran, so a replay that
//!   runs exactly that many reproduces the tree bit for bit.
//! - All node storage is reserved for the budget in [`RrtStar::new`]; the loop does not allocate.

pub mod arm;
pub mod arm_shortcut;
pub mod kdtree;

use crate::math::{Point, Real, Vec3};
use crate::scene::PreparedScene;
use crate::seeds::unit_f64;
use arm::{ArmSteer, ArmSteerSpec, ArmSteerStats};
use kdtree::KdTree;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

/// RRT* parameters. See [`RrtConfig::default`] for the defaults and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtConfig {
    /// Longest extension (m); also caps the rewiring radius, as OMPL's `range`.
    pub step_m: Real,
    /// Probability of sampling the goal, in [0, 1].
    pub goal_bias: Real,
    /// Multiplier on the asymptotically optimal RRT* radius or neighbour count (OMPL's rewire
    /// factor).
    pub rewire_factor: Real,
    /// Use the `k`-nearest variant (`k = rewire_factor (e + e/3) ln n`, OMPL's default) rather
    /// than the shrinking radius: the neighbour count stays logarithmic even where informed
    /// sampling packs the nodes densely.
    pub k_nearest: bool,
    /// Sample only the informed set once a solution exists (Gammell et al.).
    pub informed: bool,
    /// Take the straight segment when it is free (0 iterations, optimal); the raw-RRT*
    /// benchmarks turn this off.
    pub try_direct: bool,
    /// How often (in iterations) the stop flag is read.
    pub stop_check_every: u32,
}

impl Default for RrtConfig {
    /// `step_m` 0.3 m (a third of the Gen3's reach: long enough to cross the workspace in a few
    /// extensions, short enough that the rewiring radius keeps pace with the tree), goal bias
    /// 0.05 (OMPL's default), rewire factor 1.1 (OMPL's), k-nearest neighbours (OMPL's
    /// default), informed sampling on, straight line
    /// first, stop flag read every 8 iterations (an arm-steered iteration can cost a millisecond).
    fn default() -> Self {
        RrtConfig {
            step_m: 0.3,
            goal_bias: 0.05,
            rewire_factor: 1.1,
            k_nearest: true,
            informed: true,
            try_direct: true,
            stop_check_every: 8,
        }
    }
}

/// What a call to [`RrtStar::grow`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GrowReport {
    /// Iterations run by this call.
    pub iterations: u32,
    /// Whether the stop flag ended the call early.
    pub stopped: bool,
}

const NONE: u32 = u32::MAX;
/// With the arm steering, the most parents an iteration checks for the arm (cheapest first):
/// an arm edge costs a chain of IK solves and whole-arm checks, and a sample the arm cannot
/// reach from the nearest few nodes is rarely reachable from farther ones.
const ARM_PARENT_CHECKS: u32 = 3;
/// With the arm steering, the most rewires an iteration tries for the arm (in rank order).
const ARM_REWIRE_CHECKS: u32 = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Edge {
    Unknown,
    Free,
    Blocked,
}

/// The start-goal frame of the informed set (fixed per tree).
#[derive(Debug, Clone, Copy)]
struct Informed {
    /// Start-goal distance.
    c_min: Real,
    /// Unit start-goal axis, then two unit vectors completing an orthonormal frame.
    e1: Vec3,
    e2: Vec3,
    e3: Vec3,
    centre: Point,
}

impl Informed {
    fn new(start: &Point, goal: &Point) -> Self {
        let axis = goal - start;
        let c_min = axis.norm();
        let e1 = axis / c_min;
        let helper = if e1.x.abs() < 0.9 {
            Vec3::x()
        } else {
            Vec3::y()
        };
        let e2 = e1.cross(&helper).normalize();
        let e3 = e1.cross(&e2);
        Informed {
            c_min,
            e1,
            e2,
            e3,
            centre: start + 0.5 * axis,
        }
    }
}

/// One RRT* tree from `start` to `goal`.
#[derive(Debug, Clone)]
pub struct RrtStar<'s> {
    scene: &'s PreparedScene,
    start: Point,
    goal: Point,
    cfg: RrtConfig,
    capacity: usize,
    pos: Vec<Point>,
    parent: Vec<u32>,
    cost: Vec<Real>,
    first_child: Vec<u32>,
    next_sibling: Vec<u32>,
    kd: KdTree,
    /// The tree node at the goal, once connected; its cost is the solution's.
    goal_node: Option<u32>,
    // scratch
    near: Vec<u32>,
    near_cost: Vec<Real>,
    near_d2: Vec<Real>,
    near_edge: Vec<Edge>,
    near_total: Vec<Real>,
    near_rank: Vec<u128>,
    rewire: Vec<u32>,
    dfs: Vec<u32>,
    gamma: Real,
    informed: Informed,
    iterations: u32,
    first_solution_iteration: Option<u32>,
    direct: bool,
    /// The arm's joints per vertex, when the arm steers the search ([`arm`]).
    arm: Option<ArmSteer<'s>>,
}

impl<'s> RrtStar<'s> {
    /// A tree rooted at `start`, with storage for `max_iterations` iterations. The caller has
    /// checked that start and goal are free (see `candidates`).
    pub fn new(
        scene: &'s PreparedScene,
        start: Point,
        goal: Point,
        cfg: RrtConfig,
        max_iterations: u32,
    ) -> Self {
        Self::new_steered(scene, start, goal, cfg, max_iterations, None)
    }

    /// [`Self::new`] with the arm steering the search when `arm` is given: every edge must be
    /// followable by the arm from its parent's joints ([`arm`]), the straight segment included.
    pub fn new_steered(
        scene: &'s PreparedScene,
        start: Point,
        goal: Point,
        cfg: RrtConfig,
        max_iterations: u32,
        arm: Option<ArmSteerSpec<'s>>,
    ) -> Self {
        // One node per iteration, the root, and the goal node.
        let capacity = max_iterations as usize + 2;
        let b = scene.bounds();
        let extent = b.high_m - b.low_m;
        let volume = extent.x * extent.y * extent.z;
        let unit_ball = 4.0 / 3.0 * std::f64::consts::PI;
        let gamma = cfg.rewire_factor
            * 2.0
            * (1.0 + 1.0 / 3.0_f64).powf(1.0 / 3.0)
            * (volume / unit_ball).powf(1.0 / 3.0);
        let mut t = RrtStar {
            scene,
            start,
            goal,
            cfg,
            capacity,
            pos: Vec::with_capacity(capacity),
            parent: Vec::with_capacity(capacity),
            cost: Vec::with_capacity(capacity),
            first_child: Vec::with_capacity(capacity),
            next_sibling: Vec::with_capacity(capacity),
            kd: KdTree::with_capacity(capacity),
            goal_node: None,
            near: Vec::with_capacity(capacity),
            near_cost: Vec::with_capacity(capacity),
            near_d2: Vec::with_capacity(capacity),
            near_edge: Vec::with_capacity(capacity),
            near_total: Vec::with_capacity(capacity),
            near_rank: Vec::with_capacity(capacity),
            rewire: Vec::with_capacity(capacity),
            dfs: Vec::with_capacity(capacity),
            gamma,
            informed: Informed::new(&start, &goal),
            iterations: 0,
            first_solution_iteration: None,
            direct: false,
            arm: arm.and_then(|spec| ArmSteer::new(spec, capacity)),
        };
        t.add_node(start, NONE, 0.0);
        if (goal - start).norm() == 0.0 {
            t.goal_node = Some(0);
            t.first_solution_iteration = Some(0);
        } else if cfg.try_direct && scene.segment_free(&start, &goal) && t.arm_edge(0, &goal, None)
        {
            t.direct = true;
            t.first_solution_iteration = Some(0);
        }
        t
    }

    /// Whether the arm follows the tool segment from vertex `from` to `to_m` (true when the arm
    /// does not steer). `cost_m` is the cost-to-come at `to_m` (`None`: `to_m` is the goal),
    /// which sets the arrival orientation; on success the arm's arrival is ready to push.
    fn arm_edge(&mut self, from: u32, to_m: &Point, cost_m: Option<Real>) -> bool {
        let goal = self.goal;
        let from_m = self.pos[from as usize];
        let Some(arm) = self.arm.as_mut() else {
            return true;
        };
        let orientation = match cost_m {
            Some(c) => arm.orientation_at(c, (goal - to_m).norm()),
            None => arm.goal_orientation(),
        };
        arm.edge(from, &from_m, to_m, &orientation)
    }

    /// Adds a vertex; with arm steering, the arm's last arrival becomes its joints.
    fn add_steered(&mut self, p: Point, parent: u32, cost: Real, at_goal: bool) -> u32 {
        let to_goal = (self.goal - p).norm();
        if let Some(arm) = self.arm.as_mut() {
            let orientation = if at_goal {
                arm.goal_orientation()
            } else {
                arm.orientation_at(cost, to_goal)
            };
            arm.push(orientation);
        }
        self.add_node(p, parent, cost)
    }

    /// Whether vertex `to` may hang from `from` for the arm (true when the arm does not steer).
    fn arm_rewire(&mut self, from: u32, to: u32) -> bool {
        let leaf = self.first_child[to as usize] == NONE;
        let (from_m, to_m) = (self.pos[from as usize], self.pos[to as usize]);
        match self.arm.as_mut() {
            Some(arm) => arm.rewire(from, &from_m, to, &to_m, leaf),
            None => true,
        }
    }

    /// The arm's edge-check counters, when the arm steers.
    pub fn arm_stats(&self) -> Option<ArmSteerStats> {
        self.arm.as_ref().map(ArmSteer::stats)
    }

    fn add_node(&mut self, p: Point, parent: u32, cost: Real) -> u32 {
        let idx = self.kd.insert(&p);
        self.pos.push(p);
        self.parent.push(parent);
        self.cost.push(cost);
        self.first_child.push(NONE);
        self.next_sibling.push(NONE);
        if parent != NONE {
            self.link(parent, idx);
        }
        idx
    }

    fn link(&mut self, parent: u32, child: u32) {
        self.next_sibling[child as usize] = self.first_child[parent as usize];
        self.first_child[parent as usize] = child;
        self.parent[child as usize] = parent;
    }

    fn unlink(&mut self, child: u32) {
        let p = self.parent[child as usize] as usize;
        let mut cur = self.first_child[p];
        if cur == child {
            self.first_child[p] = self.next_sibling[child as usize];
        } else {
            while cur != NONE {
                let next = self.next_sibling[cur as usize];
                if next == child {
                    self.next_sibling[cur as usize] = self.next_sibling[child as usize];
                    break;
                }
                cur = next;
            }
        }
        self.next_sibling[child as usize] = NONE;
    }

    /// Whether the leg is already solved by the straight segment (no tree needed).
    pub fn is_direct(&self) -> bool {
        self.direct
    }

    /// Iterations run so far.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// Nodes in the tree (the root included).
    pub fn tree_size(&self) -> usize {
        self.pos.len()
    }

    /// The iteration after which the first solution existed (0 for a direct leg).
    pub fn first_solution_iteration(&self) -> Option<u32> {
        self.first_solution_iteration
    }

    /// Cost of the best solution so far, and the tree node it leaves the tree from.
    fn best(&self) -> Option<(u32, Real)> {
        if self.direct {
            return Some((0, (self.goal - self.start).norm()));
        }
        self.goal_node.map(|g| (g, self.cost[g as usize]))
    }

    /// Length of the best path so far (m), if any.
    pub fn best_cost(&self) -> Option<Real> {
        self.best().map(|(_, c)| c)
    }

    /// Writes the best path (start ... goal) into `out`; false (and `out` empty) if none.
    pub fn path_into(&self, out: &mut Vec<Point>) -> bool {
        out.clear();
        let Some((g, _)) = self.best() else {
            return false;
        };
        if self.direct {
            out.push(self.start);
            out.push(self.goal);
            return true;
        }
        let mut n = g;
        while n != NONE {
            out.push(self.pos[n as usize]);
            n = self.parent[n as usize];
        }
        out.reverse();
        if out.last().is_none_or(|p| *p != self.goal) {
            out.push(self.goal);
        }
        true
    }

    /// With the arm steering: writes the joints of each vertex of the best path (start ...
    /// goal, as [`Self::path_into`]; `dof` values each) into `out`. False (and `out` empty)
    /// without the arm, a path, or when the path is the direct segment (it has no goal vertex).
    pub fn path_joints_into(&self, out: &mut Vec<Real>) -> bool {
        out.clear();
        let (Some(arm), Some((g, _)), false) = (&self.arm, self.best(), self.direct) else {
            return false;
        };
        let dof = arm.joints(0).len();
        let mut n = g;
        while n != NONE {
            // Reversed vertex by vertex, so each vertex's joints are pushed in reverse too.
            out.extend(arm.joints(n).iter().rev());
            n = self.parent[n as usize];
        }
        out.reverse();
        if self.pos[g as usize] != self.goal {
            out.clear();
            return false;
        }
        debug_assert_eq!(out.len() % dof, 0);
        true
    }

    fn sample(&self, rng: &mut ChaCha8Rng, best_cost: Option<Real>) -> Point {
        if unit_f64(rng) < self.cfg.goal_bias {
            return self.goal;
        }
        let b = self.scene.bounds();
        let uniform = |rng: &mut ChaCha8Rng| {
            Point::new(
                b.low_m.x + unit_f64(rng) * (b.high_m.x - b.low_m.x),
                b.low_m.y + unit_f64(rng) * (b.high_m.y - b.low_m.y),
                b.low_m.z + unit_f64(rng) * (b.high_m.z - b.low_m.z),
            )
        };
        if let (true, Some(c_best)) = (self.cfg.informed, best_cost) {
            let Informed {
                c_min,
                e1,
                e2,
                e3,
                centre,
            } = self.informed;
            if c_min > 0.0 && c_best > c_min {
                let r1 = 0.5 * c_best;
                let r2 = 0.5 * (c_best * c_best - c_min * c_min).sqrt();
                for _ in 0..8 {
                    // Uniform in the unit ball by rejection from the cube.
                    let v = loop {
                        let v = Vec3::new(
                            2.0 * unit_f64(rng) - 1.0,
                            2.0 * unit_f64(rng) - 1.0,
                            2.0 * unit_f64(rng) - 1.0,
                        );
                        if v.norm_squared() <= 1.0 {
                            break v;
                        }
                    };
                    let p = centre + e1 * (r1 * v.x) + e2 * (r2 * v.y) + e3 * (r2 * v.z);
                    if b.contains(&p) {
                        return p;
                    }
                }
            }
        }
        uniform(rng)
    }

    fn radius(&self) -> Real {
        let n = (self.pos.len() + 1) as Real;
        (self.gamma * (n.ln() / n).powf(1.0 / 3.0)).min(self.cfg.step_m)
    }

    fn k_neighbours(&self) -> usize {
        let n = (self.pos.len() + 1) as Real;
        let k_rrt = self.cfg.rewire_factor * (std::f64::consts::E + std::f64::consts::E / 3.0);
        ((k_rrt * n.ln()).ceil() as usize).max(1)
    }

    /// One iteration. Returns false when the tree is full (no node added).
    pub fn step(&mut self, rng: &mut ChaCha8Rng) -> bool {
        self.iterations += 1;
        if self.direct {
            return true;
        }
        if self.pos.len() >= self.capacity {
            return false;
        }
        let best_before = self.best_cost();
        let x_rand = self.sample(rng, best_before);
        let Some((nearest, d2)) = self.kd.nearest(&x_rand) else {
            return true;
        };
        let d = d2.sqrt();
        if d <= 1e-12 {
            return true;
        }
        let x_near = self.pos[nearest as usize];
        let x_new = if d > self.cfg.step_m {
            x_near + (x_rand - x_near) * (self.cfg.step_m / d)
        } else {
            x_rand
        };
        if !self.scene.segment_free(&x_near, &x_new) {
            return true;
        }
        // Prune: a node that cannot improve the best solution is useless.
        if let Some(c) = best_before {
            let lower = (x_new - self.start).norm() + (self.goal - x_new).norm();
            if lower >= c {
                return true;
            }
        }
        let mut near = std::mem::take(&mut self.near);
        // `near_rank` orders the neighbours as a sorted neighbour list would (k-nearest: by
        // distance, then index; radius: by index; the nearest node, when added, last), so
        // that ties and the rewiring order do not depend on the order the index returns them.
        self.near_rank.clear();
        if self.cfg.k_nearest {
            let k = self.k_neighbours();
            self.kd
                .k_nearest_unsorted(&x_new, k, &mut near, &mut self.near_d2);
            for (&n, &d2) in near.iter().zip(&self.near_d2) {
                self.near_rank
                    .push(((d2.to_bits() as u128) << 32) | n as u128);
            }
        } else {
            let r = self.radius();
            self.kd.within(&x_new, r, &mut near);
            self.near_rank.extend(near.iter().map(|&n| n as u128));
        }
        if !near.contains(&nearest) {
            near.push(nearest);
            self.near_rank.push(u128::MAX);
        }
        self.near_cost.clear();
        self.near_edge.clear();
        self.near_total.clear();
        if !self.cfg.k_nearest {
            self.near_d2.clear();
        }
        for (k, &n) in near.iter().enumerate() {
            // The index's squared distance is the one `norm` would square-root (same
            // differences, same summation order).
            let dn = match self.near_d2.get(k) {
                Some(d2) => d2.sqrt(),
                None => (self.pos[n as usize] - x_new).norm(),
            };
            self.near_cost.push(dn);
            self.near_total.push(self.cost[n as usize] + dn);
            // With the arm steering, the nearest node's tool segment is known to be free but
            // its arm edge is not (checked when picked, like the others).
            self.near_edge.push(if n == nearest && self.arm.is_none() {
                Edge::Free
            } else {
                Edge::Unknown
            });
        }
        // Choose parent: cheapest (then lowest position in `near`) first, lazily
        // collision-checked. Only blocked edges are passed over, so picking the cheapest
        // not-blocked one each time visits them in sorted order without sorting: usually the
        // first pick is free.
        let mut parent = None;
        let mut arm_checks = 0u32;
        loop {
            if self.arm.is_some() && arm_checks >= ARM_PARENT_CHECKS {
                break;
            }
            let mut pick: Option<usize> = None;
            for (k, &t) in self.near_total.iter().enumerate() {
                if self.near_edge[k] == Edge::Blocked {
                    continue;
                }
                // Costs are finite and non-negative: `<` orders them as `total_cmp` would.
                let better = match pick {
                    None => true,
                    Some(p) => {
                        let tp = self.near_total[p];
                        t < tp || (t == tp && self.near_rank[k] < self.near_rank[p])
                    }
                };
                if better {
                    pick = Some(k);
                }
            }
            let Some(k) = pick else {
                break;
            };
            let n = near[k];
            if self.near_edge[k] == Edge::Unknown {
                arm_checks += 1;
                let tool_free =
                    n == nearest || self.scene.segment_free(&self.pos[n as usize], &x_new);
                let total = self.near_total[k];
                self.near_edge[k] = if tool_free && self.arm_edge(n, &x_new, Some(total)) {
                    Edge::Free
                } else {
                    Edge::Blocked
                };
            }
            if self.near_edge[k] == Edge::Free {
                parent = Some(k);
                break;
            }
        }
        let Some(pk) = parent else {
            self.near = near;
            return true;
        };
        let parent_node = near[pk];
        let new_cost = self.cost[parent_node as usize] + self.near_cost[pk];
        let new = self.add_steered(x_new, parent_node, new_cost, x_new == self.goal);
        // Rewire, in rank order. Rewiring only lowers costs, so a neighbour that cannot be
        // improved now cannot be later in the loop either: filter first, then order the few
        // that remain.
        self.rewire.clear();
        for (k, &n) in near.iter().enumerate() {
            if k != pk && new_cost + self.near_cost[k] < self.cost[n as usize] {
                self.rewire.push(k as u32);
            }
        }
        {
            let rank = &self.near_rank;
            self.rewire
                .sort_unstable_by(|&a, &b| rank[a as usize].cmp(&rank[b as usize]));
        }
        let mut arm_rewires = 0u32;
        for ri in 0..self.rewire.len() {
            if self.arm.is_some() && arm_rewires >= ARM_REWIRE_CHECKS {
                break;
            }
            let k = self.rewire[ri] as usize;
            let n = near[k];
            let via_new = new_cost + self.near_cost[k];
            if via_new >= self.cost[n as usize] {
                continue;
            }
            if self.near_edge[k] == Edge::Unknown {
                self.near_edge[k] = if self.scene.segment_free(&self.pos[n as usize], &x_new) {
                    Edge::Free
                } else {
                    Edge::Blocked
                };
            }
            if self.near_edge[k] != Edge::Free {
                continue;
            }
            arm_rewires += 1;
            if !self.arm_rewire(new, n) {
                continue;
            }
            let delta = via_new - self.cost[n as usize];
            self.unlink(n);
            self.link(new, n);
            self.propagate(n, delta);
        }
        self.near = near;
        // Goal connection.
        let to_goal = (self.goal - x_new).norm();
        if to_goal <= self.cfg.step_m {
            match self.goal_node {
                None if to_goal == 0.0 => self.goal_node = Some(new),
                None => {
                    let goal = self.goal;
                    if self.pos.len() < self.capacity
                        && self.scene.segment_free(&x_new, &goal)
                        && self.arm_edge(new, &goal, None)
                    {
                        let g = self.add_steered(goal, new, new_cost + to_goal, true);
                        self.goal_node = Some(g);
                    }
                }
                Some(g) if g != new => {
                    let via_new = new_cost + to_goal;
                    if via_new < self.cost[g as usize]
                        && self.scene.segment_free(&x_new, &self.goal)
                        && self.arm_rewire(new, g)
                    {
                        let delta = via_new - self.cost[g as usize];
                        self.unlink(g);
                        self.link(new, g);
                        self.propagate(g, delta);
                    }
                }
                Some(_) => {}
            }
            if self.goal_node.is_some() && self.first_solution_iteration.is_none() {
                self.first_solution_iteration = Some(self.iterations);
            }
        }
        true
    }

    /// Adds `delta` to the cost of `root` and its whole subtree.
    fn propagate(&mut self, root: u32, delta: Real) {
        self.dfs.clear();
        self.dfs.push(root);
        while let Some(n) = self.dfs.pop() {
            self.cost[n as usize] += delta;
            let mut c = self.first_child[n as usize];
            while c != NONE {
                self.dfs.push(c);
                c = self.next_sibling[c as usize];
            }
        }
    }

    /// Runs up to `iterations` iterations, reading `stop` before every
    /// [`RrtConfig::stop_check_every`]-th one.
    pub fn grow(&mut self, rng: &mut ChaCha8Rng, iterations: u32, stop: &AtomicBool) -> GrowReport {
        let every = self.cfg.stop_check_every.max(1);
        for i in 0..iterations {
            if i % every == 0 && stop.load(Ordering::Relaxed) {
                return GrowReport {
                    iterations: i,
                    stopped: true,
                };
            }
            self.step(rng);
        }
        GrowReport {
            iterations,
            stopped: false,
        }
    }
}

/// RRT* through a list of waypoints (start, vias..., goal), one tree per leg.
///
/// Iterations are dealt round-robin over the legs that still need a tree (legs solved by a
/// straight segment take none), so the state after `n` iterations depends on `n` only, not on
/// how the budget was split between calls: a replay of the recorded total reproduces it.
#[derive(Debug, Clone)]
pub struct LegsPlanner<'s> {
    legs: Vec<RrtStar<'s>>,
    active: Vec<usize>,
    iterations: u32,
    stop_check_every: u32,
}

impl<'s> LegsPlanner<'s> {
    /// Trees for the consecutive pairs of `waypoints` (at least two), storage for
    /// `max_iterations` in total.
    pub fn new(
        scene: &'s PreparedScene,
        waypoints: &[Point],
        cfg: RrtConfig,
        max_iterations: u32,
    ) -> Self {
        Self::new_steered(scene, waypoints, cfg, max_iterations, None)
    }

    /// [`Self::new`] with the arm steering each leg's search ([`arm::LegsArmSpec::leg`]).
    pub fn new_steered(
        scene: &'s PreparedScene,
        waypoints: &[Point],
        cfg: RrtConfig,
        max_iterations: u32,
        arm: Option<&arm::LegsArmSpec<'s>>,
    ) -> Self {
        // Size each tree for the iterations round-robin will deal it. With the arm steering,
        // a tool-free straight segment may still need a tree, so every leg of length gets one.
        let needs_tree = |w: &[Point]| {
            w[0] != w[1] && (arm.is_some() || !(cfg.try_direct && scene.segment_free(&w[0], &w[1])))
        };
        let n_active = waypoints.windows(2).filter(|w| needs_tree(w)).count();
        let per_leg = max_iterations.div_ceil(n_active.max(1) as u32);
        let legs: Vec<RrtStar<'s>> = waypoints
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let cap = if needs_tree(w) { per_leg } else { 0 };
                let spec = arm.and_then(|a| a.leg(i, &w[0]));
                RrtStar::new_steered(scene, w[0], w[1], cfg, cap, spec)
            })
            .collect();
        let active = (0..legs.len())
            .filter(|&i| !legs[i].is_direct() && legs[i].first_solution_iteration() != Some(0))
            .collect();
        LegsPlanner {
            legs,
            active,
            iterations: 0,
            stop_check_every: cfg.stop_check_every.max(1),
        }
    }

    /// The legs' trees.
    pub fn legs(&self) -> &[RrtStar<'s>] {
        &self.legs
    }

    /// Total iterations run.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// Runs up to `iterations` more iterations (see [`RrtStar::grow`] for the stop flag).
    pub fn grow(&mut self, rng: &mut ChaCha8Rng, iterations: u32, stop: &AtomicBool) -> GrowReport {
        if self.active.is_empty() {
            return GrowReport {
                iterations: 0,
                stopped: false,
            };
        }
        for i in 0..iterations {
            if i % self.stop_check_every == 0 && stop.load(Ordering::Relaxed) {
                return GrowReport {
                    iterations: i,
                    stopped: true,
                };
            }
            let leg = self.active[self.iterations as usize % self.active.len()];
            self.legs[leg].step(rng);
            self.iterations += 1;
        }
        GrowReport {
            iterations,
            stopped: false,
        }
    }

    /// Total tree size over the legs.
    pub fn tree_size(&self) -> usize {
        self.legs.iter().map(RrtStar::tree_size).sum()
    }

    /// The concatenated best path, and the index in `out` where each leg ends (the via and goal
    /// positions); false if some leg has no solution yet.
    pub fn path_into(
        &self,
        out: &mut Vec<Point>,
        leg_ends: &mut Vec<usize>,
        scratch: &mut Vec<Point>,
    ) -> bool {
        out.clear();
        leg_ends.clear();
        for leg in &self.legs {
            if !leg.path_into(scratch) {
                out.clear();
                leg_ends.clear();
                return false;
            }
            let skip = usize::from(!out.is_empty());
            out.extend(scratch.iter().skip(skip));
            leg_ends.push(out.len() - 1);
        }
        true
    }

    /// Each leg's [`RrtStar::path_joints_into`] (`None` for a leg that has none).
    pub fn path_joints(&self) -> Vec<Option<Vec<Real>>> {
        self.legs
            .iter()
            .map(|leg| {
                let mut q = Vec::new();
                leg.path_joints_into(&mut q).then_some(q)
            })
            .collect()
    }

    /// The arm's edge-check counters summed over the legs, when the arm steers.
    pub fn arm_stats(&self) -> Option<ArmSteerStats> {
        self.legs
            .iter()
            .filter_map(RrtStar::arm_stats)
            .reduce(|a, b| ArmSteerStats {
                edges: a.edges + b.edges,
                rejected: a.rejected + b.rejected,
                solves: a.solves + b.solves,
                unconverged: a.unconverged + b.unconverged,
                out_of_reach: a.out_of_reach + b.out_of_reach,
                tool_contacts: a.tool_contacts + b.tool_contacts,
                jumps: a.jumps + b.jumps,
                contacts: a.contacts + b.contacts,
                configurations: a.configurations + b.configurations,
            })
    }

    /// Sum of the legs' best costs, if every leg has one.
    pub fn best_cost(&self) -> Option<Real> {
        self.legs.iter().map(RrtStar::best_cost).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeds;

    /// The wall with a window (`test_util::wall_gap`), boxes inflated by `margin`.
    fn wall_scene(margin: Real) -> PreparedScene {
        crate::test_util::wall_gap(margin, 0.0).prepare(16).unwrap()
    }

    #[test]
    fn solves_wall_gap_with_a_valid_path() {
        let scene = wall_scene(0.05);
        let start = Point::new(-0.6, -0.3, 0.4);
        let goal = Point::new(0.6, -0.3, 0.4);
        let mut t = RrtStar::new(&scene, start, goal, RrtConfig::default(), 3000);
        let mut rng = seeds::rng(1, seeds::RRT_CANDIDATE_BASE);
        let rep = t.grow(&mut rng, 3000, &AtomicBool::new(false));
        assert_eq!(rep.iterations, 3000);
        let mut path = Vec::new();
        assert!(t.path_into(&mut path));
        assert_eq!(path[0], start);
        assert_eq!(*path.last().unwrap(), goal);
        let len: Real = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!((len - t.best_cost().unwrap()).abs() < 1e-9);
        assert!(len >= 1.849854 - 1e-6, "shorter than the optimum: {len}");
        for w in path.windows(2) {
            assert!(scene.segment_free(&w[0], &w[1]));
        }
    }

    #[test]
    fn tree_costs_are_consistent_after_rewiring() {
        let scene = wall_scene(0.05);
        let mut t = RrtStar::new(
            &scene,
            Point::new(-0.6, -0.3, 0.4),
            Point::new(0.6, -0.3, 0.4),
            RrtConfig::default(),
            1500,
        );
        let mut rng = seeds::rng(3, seeds::RRT_CANDIDATE_BASE);
        t.grow(&mut rng, 1500, &AtomicBool::new(false));
        for n in 1..t.tree_size() {
            let p = t.parent[n] as usize;
            let c = t.cost[p] + (t.pos[n] - t.pos[p]).norm();
            assert!((c - t.cost[n]).abs() < 1e-9, "node {n}");
        }
    }

    #[test]
    fn replay_of_stopped_run_matches() {
        let scene = wall_scene(0.05);
        let start = Point::new(-0.6, -0.3, 0.4);
        let goal = Point::new(0.6, -0.3, 0.4);
        let cfg = RrtConfig {
            stop_check_every: 16,
            ..RrtConfig::default()
        };
        let mut a = RrtStar::new(&scene, start, goal, cfg, 4000);
        let mut ra = seeds::rng(9, 2);
        let stop = AtomicBool::new(false);
        a.grow(&mut ra, 700, &stop);
        stop.store(true, Ordering::Relaxed);
        let rep = a.grow(&mut ra, 3300, &stop);
        assert!(rep.stopped);
        assert_eq!(rep.iterations, 0);
        assert_eq!(a.iterations(), 700);
        // Replay: one call with the recorded count.
        let mut b = RrtStar::new(&scene, start, goal, cfg, 4000);
        let mut rb = seeds::rng(9, 2);
        b.grow(&mut rb, 700, &AtomicBool::new(false));
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        assert_eq!(a.path_into(&mut pa), b.path_into(&mut pb));
        assert_eq!(pa.len(), pb.len());
        for (x, y) in pa.iter().zip(&pb) {
            for i in 0..3 {
                assert_eq!(x[i].to_bits(), y[i].to_bits());
            }
        }
        assert_eq!(a.tree_size(), b.tree_size());
    }

    #[test]
    fn direct_segment_and_via_legs() {
        let scene = wall_scene(0.05);
        let wps = [
            Point::new(-0.6, -0.3, 0.4),
            Point::new(-0.6, 0.5, 0.4),
            Point::new(0.6, 0.5, 0.4),
        ];
        let mut lp = LegsPlanner::new(&scene, &wps, RrtConfig::default(), 4000);
        assert!(lp.legs()[0].is_direct());
        assert!(!lp.legs()[1].is_direct());
        let mut rng = seeds::rng(5, 0);
        lp.grow(&mut rng, 4000, &AtomicBool::new(false));
        let (mut path, mut ends, mut s) = (Vec::new(), Vec::new(), Vec::new());
        assert!(lp.path_into(&mut path, &mut ends, &mut s));
        assert_eq!(ends.len(), 2);
        assert_eq!(path[ends[0]], wps[1]);
        assert_eq!(path[ends[1]], wps[2]);
        assert_eq!(lp.legs()[1].iterations(), 4000);
    }
}
