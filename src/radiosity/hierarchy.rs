//! Per-polygon patch hierarchies (docs/method.md, sections 1.2, 1.6, 1.7): one full quadtree per polygon over
//! its parameter square, down to the polygon's depth, with radiosity `B`, unshot radiosity `dB`
//! and unpushed radiosity `dI` per node and RGB channel, plus the greedy shooter choice.
//!
//! Storage is struct-of-arrays over all polygons: polygon `p`'s node `n` lives at
//! `offset(p) + n.local_index()` in `b`, `db`, `di` and `area`.
//!
//! Invariants kept between calls:
//! - `B` and `dB` are always *pulled*: every internal node holds the area-weighted mean of its
//!   children. Only `dI` is pending, and only in polygons marked dirty.
//! - An internal node's area is the sum of its children's areas (leaf areas come from the exact
//!   planar-quadrilateral formula of [`NodeId::area`]), so area-weighted pulls conserve power up
//!   to rounding.
//! - `polygon_unshot_power(p)` = sum over leaves of `area * dB` plus pending `area * dI` in `p`,
//!   kept current in O(1) as `dI` arrives and recomputed exactly at each push-pull.
//! - `total_power()` = emitted + reflected, where reflected accumulates every `area * dI` added.

use crate::error::try_vec;
use crate::error::{Error, Result, Setting};
use crate::radiosity::near::NearIndex;
use crate::radiosity::node::{level_offset, tree_size, NodeId, MAX_LEVEL, MAX_POLYGONS};
use crate::scene::{bilinear, Polygon, Rgb, Scene};
use glam::DVec3;
use serde::Serialize;

/// Most nodes (all polygons, all levels) a hierarchy may hold: 80 bytes each, so 8 GB.
pub const MAX_NODES: usize = 100_000_000;

/// How finely polygons are subdivided and where the shooter descent stops.
#[derive(Clone, Debug, Serialize)]
pub struct HierarchySettings {
    /// Target leaf size (edge length, scene units): a polygon of side `s` gets
    /// `ceil(log2(s / patch_size))` levels below its root.
    pub patch_size: f64,
    /// Deepest level any polygon may get (`<= node::MAX_LEVEL`).
    pub max_level: u8,
    /// The shooter descent stops before a node whose size (`sqrt(area)`) is below this.
    pub shooter_size: f64,
    /// The shooter descent stops before a node whose unshot power is below this fraction of the
    /// scene's total unshot power.
    pub min_power_fraction: f64,
    /// Strong shooters are shot finer: the descent goes on below `shooter_size`, down to a
    /// quarter of it, while the child carries at least this fraction of the scene's unshot
    /// power. A shot's discretisation error is in proportion to its power, and the strongest
    /// shots (a scene's one bright light) carry most of the answer; a hall of many lights has
    /// no shot that strong and is shot as before. 0: off, the paper's shooters.
    pub strong_fraction: f64,
    /// Near shooters are shot finer: the descent goes on below `shooter_size`, down to
    /// [`HierarchySettings::NEAR_SHOOTER_DIVISOR`] of it, past a node whose centre lies within
    /// this many of its sizes of another polygon in front of it ([`super::near`]): contact
    /// lines, corners, furniture on a floor. 0: off, the paper's shooters.
    pub near_fraction: f64,
    /// Leave out what cannot change the result: polygons that neither reflect nor emit keep
    /// only their root. `false` (`--no-leave-out`) gives them the depth their size asks for.
    pub leave_out: bool,
    /// Quads longer than this many times their width are cut into near-square pieces before
    /// the hierarchies are built ([`Scene::split_elongated`], pieces no shorter than
    /// `patch_size`); `0` (`--max-aspect 0`) keeps every polygon whole.
    pub max_aspect: f64,
}

impl HierarchySettings {
    /// Defaults scaled to the scene: leaves about 1/128 of its diagonal, shooters no smaller than
    /// 1/16 of it.
    pub fn for_scene(scene: &Scene) -> HierarchySettings {
        let d = scene.diagonal();
        let d = if d.is_finite() && d > 0.0 { d } else { 1.0 };
        HierarchySettings {
            patch_size: d / Self::PATCHES_PER_DIAGONAL,
            max_level: Self::DEFAULT_MAX_LEVEL,
            shooter_size: d / Self::SHOOTERS_PER_DIAGONAL,
            min_power_fraction: 1e-3,
            strong_fraction: Self::DEFAULT_STRONG_FRACTION,
            near_fraction: Self::DEFAULT_NEAR_FRACTION,
            leave_out: true,
            max_aspect: Self::DEFAULT_MAX_ASPECT,
        }
    }

    /// Default [`HierarchySettings::strong_fraction`]: a child with a sixteenth of the unshot
    /// power (a light that dominates the scene is shot as 16 nodes, each a sixteenth).
    pub const DEFAULT_STRONG_FRACTION: f64 = 1.0 / 16.0;
    /// How far below `shooter_size` a strong shooter may go: a quarter of it.
    pub const STRONG_SHOOTER_DIVISOR: f64 = 4.0;
    /// Default [`HierarchySettings::near_fraction`]: half a size, a node that another
    /// polygon comes within its own extent of. Cornell box, default stop, against the
    /// path-traced reference and alternating with the build before the error control
    /// (`scripts/default_cost.sh`): lit RMS 1.32 % at two sizes in 2.9x that build's time,
    /// 1.48 % at half a size in 1.6x (0: 1.95 % in 1.2x; docs/results.md, "What the error
    /// control costs").
    pub const DEFAULT_NEAR_FRACTION: f64 = 0.5;
    /// How far below `shooter_size` a near shooter may go.
    pub const NEAR_SHOOTER_DIVISOR: f64 = 2.0;

    /// Default leaf size: the scene's diagonal over this.
    pub const PATCHES_PER_DIAGONAL: f64 = 128.0;
    /// Default smallest shooter: the scene's diagonal over this.
    pub const SHOOTERS_PER_DIAGONAL: f64 = 16.0;
    /// Default deepest quadtree level.
    pub const DEFAULT_MAX_LEVEL: u8 = 10;
    /// Default aspect above which a quad is cut into near-square pieces.
    pub const DEFAULT_MAX_ASPECT: f64 = 4.0;

    /// Range checks; errors name the setting ([`Setting`]).
    pub fn validate(&self) -> Result<()> {
        if !(self.patch_size.is_finite() && self.patch_size > 0.0) {
            return Err(Error::setting(
                Setting::PatchSize,
                format!("{} must be finite and > 0", self.patch_size),
            ));
        }
        if self.max_level > MAX_LEVEL {
            return Err(Error::setting(
                Setting::MaxLevel,
                format!(
                    "{} exceeds {MAX_LEVEL}, the deepest level the ID encoding holds exactly",
                    self.max_level
                ),
            ));
        }
        if !(self.max_aspect == 0.0 || (self.max_aspect >= 1.0 && self.max_aspect.is_finite())) {
            return Err(Error::setting(
                Setting::MaxAspect,
                format!(
                    "{} must be 0 (never split) or a finite value >= 1",
                    self.max_aspect
                ),
            ));
        }
        if self.shooter_size.is_nan() || self.shooter_size < 0.0 {
            return Err(Error::setting(
                Setting::ShooterSize,
                format!("{} must be >= 0", self.shooter_size),
            ));
        }
        if !(self.strong_fraction >= 0.0 && self.strong_fraction <= 1.0) {
            return Err(Error::setting(
                Setting::StrongFraction,
                format!("{} must be in [0, 1]", self.strong_fraction),
            ));
        }
        if !(self.near_fraction >= 0.0 && self.near_fraction.is_finite()) {
            return Err(Error::setting(
                Setting::NearFraction,
                format!("{} must be finite and >= 0", self.near_fraction),
            ));
        }
        if !(self.min_power_fraction >= 0.0 && self.min_power_fraction < 1.0) {
            return Err(Error::setting(
                Setting::MinPowerFraction,
                format!("{} must be in [0, 1)", self.min_power_fraction),
            ));
        }
        Ok(())
    }

    /// The depth rule: `clamp(ceil(log2(sqrt(area) / patch_size)), 0, max_level)`; a polygon
    /// that can neither shoot nor receive (no emission, reflectance 0) gets only its root.
    pub fn depth_for(&self, poly: &Polygon) -> u8 {
        if self.leave_out && !poly.is_emitter() && !poly.is_reflector() {
            return 0;
        }
        self.full_depth_for(poly)
    }

    /// The level count of the shared ID texture: the deepest polygon's depth by the depth
    /// rule, whether or not leave-out trims inert polygons, so a scene is solved with the same
    /// texture either way. (The texture's size alone moves lavapipe's mip rounding for a few
    /// pixels: up to 2.9 % on single objects between 7 and 10 levels, measured on the hall.)
    pub fn texture_levels(&self, scene: &Scene) -> u8 {
        scene
            .polygons
            .iter()
            .map(|p| self.full_depth_for(p))
            .max()
            .unwrap_or(0)
    }

    /// The depth rule without leave-out.
    fn full_depth_for(&self, poly: &Polygon) -> u8 {
        let ratio = poly.area.sqrt() / self.patch_size;
        if ratio.is_nan() || ratio <= 1.0 {
            return 0;
        }
        let levels = ratio.log2().ceil();
        if levels >= f64::from(self.max_level) {
            self.max_level
        } else {
            levels as u8
        }
    }
}

/// The node chosen to shoot next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shooter {
    pub polygon: usize,
    pub node: NodeId,
    /// The node's unshot radiosity `dB`.
    pub unshot: Rgb,
    /// `area * dB`.
    pub power: Rgb,
    pub area: f64,
    /// Levels the descent went below the shooter size because the node was near
    /// ([`HierarchySettings::near_fraction`]): the shot's resolution is that of its ancestor
    /// this many levels up (`4^levels` times the power), so a near node's links are as fine as
    /// those its parent's shot would have made.
    pub near_levels: u8,
}

/// Counters for the report: how often push-pulls ran and how often the greedy choice avoided one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct HierarchyStats {
    /// Push-pulls run (per polygon).
    pub push_pulls: u64,
    /// Shooter choices whose polygon was clean, so no push-pull was needed.
    pub push_pulls_skipped: u64,
    /// Nodes visited by all push-pulls together (their cost).
    pub push_pull_nodes: u64,
}

/// All polygons' hierarchies.
#[derive(Clone, Debug)]
pub struct Hierarchy {
    settings: HierarchySettings,
    depth: Vec<u8>,
    /// `offset[p]..offset[p + 1]` are polygon `p`'s nodes.
    offset: Vec<usize>,
    area: Vec<f64>,
    b: Vec<Rgb>,
    db: Vec<Rgb>,
    di: Vec<Rgb>,
    /// Per polygon: sum of leaf `area * dB` plus pending `area * dI`.
    unshot_power: Vec<Rgb>,
    dirty: Vec<bool>,
    /// Per polygon: bit `l` set when some node of level `l` holds `dI`.
    unpushed_levels: Vec<u16>,
    emitted: Rgb,
    reflected: Rgb,
    leaf_count: usize,
    stats: HierarchyStats,
    /// Seconds spent in push-pulls run by `choose_shooter`.
    push_pull_s: f64,
    /// Which shooter nodes have receivers near ([`HierarchySettings::near_fraction`]).
    near: NearIndex,
    /// Per polygon, its part of [`Hierarchy::leaf_unshot_magnitude`], and whether its `dB` or
    /// `dI` changed since (then it is computed again).
    magnitude: Vec<Rgb>,
    magnitude_stale: Vec<bool>,
    magnitude_scratch: Vec<Rgb>,
    /// Shooter groups ([`Hierarchy::set_shooter_groups`]): per polygon its group, equal for
    /// adjacent polygons only. `None`: each polygon by itself.
    shooter_groups: Option<Vec<u32>>,
}

/// Weight of negative unshot power in the shooter choice (see `choose_shooter`).
const NEGATIVE_PRIORITY: f64 = 1.0 / 16.0;

/// Rank of unshot power `s` in the shooter choice.
fn priority(s: f64) -> f64 {
    if s >= 0.0 {
        s
    } else {
        -s * NEGATIVE_PRIORITY
    }
}

fn sum3(v: Rgb) -> f64 {
    v[0] + v[1] + v[2]
}

fn scaled(a: f64, v: Rgb) -> Rgb {
    [a * v[0], a * v[1], a * v[2]]
}

fn add_assign(acc: &mut Rgb, v: Rgb) {
    for k in 0..3 {
        acc[k] += v[k];
    }
}

/// Indices (within one level of side `n1 = 2 * n0`) of the four children of parent `(px, py)`.
#[inline]
fn child_indices(px: usize, py: usize, n1: usize) -> [usize; 4] {
    let i00 = 2 * py * n1 + 2 * px;
    [i00, i00 + 1, i00 + n1, i00 + n1 + 1]
}

/// Area-weighted mean of four children.
#[inline]
fn weighted_mean(parent_area: f64, ca: [f64; 4], cv: [Rgb; 4]) -> Rgb {
    let mut out = [0.0; 3];
    for k in 0..3 {
        let s = ca[0] * cv[0][k] + ca[1] * cv[1][k] + ca[2] * cv[2][k] + ca[3] * cv[3][k];
        out[k] = if parent_area > 0.0 {
            s / parent_area
        } else {
            // Degenerate (zero-area) polygon: no weights, plain mean.
            0.25 * (cv[0][k] + cv[1][k] + cv[2][k] + cv[3][k])
        };
    }
    out
}

/// Leaf areas of `poly` at `depth` from a grid of mapped points, then internal areas as sums of
/// children. `area` is the polygon's whole tree.
fn fill_areas(poly: &Polygon, depth: u8, area: &mut [f64]) {
    let n = 1usize << depth;
    let inv = 1.0 / n as f64; // exact: n is a power of two, so grid points match NodeId::uv_rect
    let leaf = level_offset(depth);
    let row = |v: f64| -> Vec<DVec3> {
        (0..=n)
            .map(|i| bilinear(&poly.corners, i as f64 * inv, v))
            .collect()
    };
    let mut r0 = row(0.0);
    for y in 0..n {
        let r1 = row((y + 1) as f64 * inv);
        for x in 0..n {
            // NodeId::area's formula: half the cross product of the diagonals.
            area[leaf + y * n + x] = 0.5 * (r1[x + 1] - r0[x]).cross(r1[x] - r0[x + 1]).length();
        }
        r0 = r1;
    }
    for l in (0..depth).rev() {
        let (upper, lower) = area.split_at_mut(level_offset(l + 1));
        let parents = &mut upper[level_offset(l)..];
        let n0 = 1usize << l;
        for py in 0..n0 {
            for px in 0..n0 {
                let c = child_indices(px, py, 2 * n0);
                parents[py * n0 + px] = lower[c[0]] + lower[c[1]] + lower[c[2]] + lower[c[3]];
            }
        }
    }
}

impl Hierarchy {
    /// Builds every polygon's tree; `B = dB = E`, `dI = 0`.
    pub fn new(scene: &Scene, s: &HierarchySettings) -> Result<Hierarchy> {
        s.validate()?;
        let count = scene.polygons.len();
        if count > MAX_POLYGONS {
            return Err(Error::IdLimit(format!(
                "{count} polygons exceed the {MAX_POLYGONS} the ID encoding holds"
            )));
        }
        let depth: Vec<u8> = scene.polygons.iter().map(|p| s.depth_for(p)).collect();
        let mut offset = Vec::with_capacity(count + 1);
        let mut total = 0usize;
        let mut leaf_count = 0usize;
        for &d in &depth {
            offset.push(total);
            total = total.saturating_add(tree_size(d));
            leaf_count += 1usize << (2 * d as usize);
            if total > MAX_NODES {
                return Err(Error::setting(
                    Setting::PatchSize,
                    format!(
                        "{} is too fine: the hierarchies would exceed {MAX_NODES} nodes; \
                         raise the patch size or lower the deepest level",
                        s.patch_size
                    ),
                ));
            }
        }
        offset.push(total);

        let mut area = try_vec(total, 0.0, "hierarchy areas")?;
        let mut b = try_vec(total, [0.0; 3], "hierarchy radiosity")?;
        let db = try_vec(total, [0.0; 3], "hierarchy unshot radiosity")?;
        let di = try_vec(total, [0.0; 3], "hierarchy unpushed radiosity")?;
        let mut unshot_power = vec![[0.0; 3]; count];
        let mut emitted = [0.0; 3];
        for (p, poly) in scene.polygons.iter().enumerate() {
            let (lo, hi) = (offset[p], offset[p + 1]);
            fill_areas(poly, depth[p], &mut area[lo..hi]);
            if poly.is_emitter() {
                b[lo..hi].fill(poly.emission);
                let leaf_area: f64 = area[lo + level_offset(depth[p])..hi].iter().sum();
                let power = scaled(leaf_area, poly.emission);
                unshot_power[p] = power;
                add_assign(&mut emitted, power);
            }
        }
        Ok(Hierarchy {
            shooter_groups: None,
            near: NearIndex::new(scene, s.near_fraction),
            settings: s.clone(),
            depth,
            offset,
            area,
            db: {
                let mut db = db;
                db.copy_from_slice(&b);
                db
            },
            b,
            di,
            unshot_power,
            dirty: vec![false; count],
            unpushed_levels: vec![0; count],
            emitted,
            reflected: [0.0; 3],
            leaf_count,
            stats: HierarchyStats::default(),
            push_pull_s: 0.0,
            magnitude: vec![[0.0; 3]; count],
            magnitude_stale: vec![true; count],
            magnitude_scratch: Vec::new(),
        })
    }

    pub fn settings(&self) -> &HierarchySettings {
        &self.settings
    }

    pub fn polygon_count(&self) -> usize {
        self.depth.len()
    }

    /// Polygon `p`'s deepest level (its leaves).
    pub fn depth(&self, p: usize) -> u8 {
        self.depth[p]
    }

    /// The deepest level of any polygon (0 for an empty scene).
    pub fn max_depth(&self) -> u8 {
        self.depth.iter().copied().max().unwrap_or(0)
    }

    /// Nodes of all polygons, all levels.
    pub fn node_count(&self) -> usize {
        self.area.len()
    }

    /// Leaves (patches) of all polygons.
    pub fn leaf_count(&self) -> usize {
        self.leaf_count
    }

    /// First global index of polygon `p`'s tree.
    pub fn offset(&self, p: usize) -> usize {
        self.offset[p]
    }

    /// Global index of `node` of polygon `p`. Panics when `node` is below `p`'s depth: it would
    /// silently address another polygon.
    #[inline]
    pub fn global_index(&self, p: usize, node: NodeId) -> usize {
        assert!(
            node.level <= self.depth[p],
            "node {node:?} below polygon {p}'s depth {}",
            self.depth[p]
        );
        self.offset[p] + node.local_index()
    }

    /// `node` itself, or its ancestor at `p`'s depth when it is finer than `p`'s tree.
    pub fn clamp_to_depth(&self, p: usize, node: NodeId) -> NodeId {
        if node.level > self.depth[p] {
            node.ancestor(self.depth[p])
        } else {
            node
        }
    }

    #[inline]
    pub fn area(&self, p: usize, node: NodeId) -> f64 {
        self.area[self.global_index(p, node)]
    }

    /// Area of the node at global index `g` ([`Hierarchy::global_index`]).
    pub fn area_at(&self, g: usize) -> f64 {
        self.area[g]
    }

    /// `B` of a node; includes pending `dI` only after `push_pull(p)`.
    pub fn radiosity(&self, p: usize, node: NodeId) -> Rgb {
        self.b[self.global_index(p, node)]
    }

    /// `dB` of a node.
    pub fn unshot(&self, p: usize, node: NodeId) -> Rgb {
        self.db[self.global_index(p, node)]
    }

    /// `dI` of a node (pending until the next push-pull).
    pub fn unpushed(&self, p: usize, node: NodeId) -> Rgb {
        self.di[self.global_index(p, node)]
    }

    /// Polygon `p`'s leaves with their `B`, row by row.
    pub fn leaves(&self, p: usize) -> impl Iterator<Item = (NodeId, Rgb)> + '_ {
        let l = self.depth[p];
        let base = self.offset[p] + level_offset(l);
        (0..1u32 << (2 * u32::from(l)))
            .map(move |pos| (NodeId::from_position(l, pos), self.b[base + pos as usize]))
    }

    /// True when `p` holds `dI` not yet pushed.
    pub fn is_dirty(&self, p: usize) -> bool {
        self.dirty[p]
    }

    /// Seconds spent in the push-pulls that `choose_shooter` ran.
    pub fn push_pull_seconds(&self) -> f64 {
        self.push_pull_s
    }

    pub fn stats(&self) -> HierarchyStats {
        self.stats
    }

    /// Adds received radiosity `d` (already `rho * dB_shooter * F`) to `dI` of `node` of `p`.
    /// O(1): keeps `p`'s unshot power and the reflected total current.
    #[inline]
    pub fn add_unpushed(&mut self, p: usize, node: NodeId, d: Rgb) {
        debug_assert!(
            d.iter().all(|v| v.is_finite()),
            "non-finite dI {d:?} for polygon {p} node {node:?}"
        );
        if d == [0.0; 3] {
            return;
        }
        let i = self.global_index(p, node);
        let a = self.area[i];
        let power = scaled(a, d);
        add_assign(&mut self.di[i], d);
        add_assign(&mut self.unshot_power[p], power);
        add_assign(&mut self.reflected, power);
        self.dirty[p] = true;
        self.magnitude_stale[p] = true;
        self.unpushed_levels[p] |= 1 << node.level;
    }

    /// Push-pull of polygon `p` when it is dirty: `dI` goes down to the leaves, into `B` and
    /// `dB` there, and `B`, `dB` are pulled up again. O(nodes of p). Returns whether it ran.
    pub fn push_pull(&mut self, p: usize) -> bool {
        if !self.dirty[p] {
            return false;
        }
        let depth = self.depth[p];
        let (lo, hi) = (self.offset[p], self.offset[p + 1]);
        let area = &self.area[lo..hi];
        let di = &mut self.di[lo..hi];
        let b = &mut self.b[lo..hi];
        let db = &mut self.db[lo..hi];

        // Push: levels above the shallowest one that received anything hold no dI.
        let first = self.unpushed_levels[p]
            .trailing_zeros()
            .min(u32::from(depth)) as u8;
        for l in first..depth {
            let (upper, lower) = di.split_at_mut(level_offset(l + 1));
            let parents = &mut upper[level_offset(l)..];
            let n0 = 1usize << l;
            for py in 0..n0 {
                for px in 0..n0 {
                    let d = std::mem::replace(&mut parents[py * n0 + px], [0.0; 3]);
                    if d != [0.0; 3] {
                        for c in child_indices(px, py, 2 * n0) {
                            add_assign(&mut lower[c], d);
                        }
                    }
                }
            }
        }
        let leaf = level_offset(depth);
        let mut unshot = [0.0; 3];
        for i in leaf..hi - lo {
            let d = std::mem::replace(&mut di[i], [0.0; 3]);
            add_assign(&mut b[i], d);
            add_assign(&mut db[i], d);
            for k in 0..3 {
                unshot[k] += area[i] * db[i][k];
            }
        }

        // Pull.
        for l in (0..depth).rev() {
            let n0 = 1usize << l;
            let (p0, p1) = (level_offset(l), level_offset(l + 1));
            let (b_up, b_low) = b.split_at_mut(p1);
            let (db_up, db_low) = db.split_at_mut(p1);
            let (a_par, a_ch) = (&area[p0..p1], &area[p1..]);
            for py in 0..n0 {
                for px in 0..n0 {
                    let c = child_indices(px, py, 2 * n0);
                    let ca = c.map(|i| a_ch[i]);
                    let j = py * n0 + px;
                    b_up[p0 + j] = weighted_mean(a_par[j], ca, c.map(|i| b_low[i]));
                    db_up[p0 + j] = weighted_mean(a_par[j], ca, c.map(|i| db_low[i]));
                }
            }
        }

        self.unshot_power[p] = unshot;
        self.dirty[p] = false;
        self.unpushed_levels[p] = 0;
        self.stats.push_pulls += 1;
        self.stats.push_pull_nodes += (hi - lo) as u64;
        true
    }

    /// Push-pull of every dirty polygon (before output).
    pub fn push_pull_all(&mut self) {
        for p in 0..self.polygon_count() {
            self.push_pull(p);
        }
    }

    /// Unshot power of polygon `p`, pending `dI` included. O(1).
    pub fn polygon_unshot_power(&self, p: usize) -> Rgb {
        self.unshot_power[p]
    }

    /// Unshot power of the scene, pending `dI` included. O(polygons).
    /// Sum over polygons of the magnitude of their unshot power (channels summed): the
    /// residual measure when overshooting makes some of it negative.
    pub fn unshot_power_abs(&self) -> f64 {
        self.unshot_power.iter().map(|&u| sum3(u).abs()).sum()
    }

    /// Per channel, the sum over every leaf of the magnitude of its unshot power, the pending
    /// `dI` above it pushed down: `sum |A_leaf (dB_leaf + sum of dI on its ancestors and
    /// itself)|`. At least [`Hierarchy::unshot_power_abs_rgb`], and more where one polygon
    /// holds both an overshoot's debt (negative) and unshot power (positive) that its sum
    /// cancels. Cached per polygon; O(nodes) of the polygons changed since the last call.
    pub fn leaf_unshot_magnitude(&mut self) -> Rgb {
        let mut acc = std::mem::take(&mut self.magnitude_scratch);
        for p in 0..self.depth.len() {
            if !self.magnitude_stale[p] {
                continue;
            }
            self.magnitude_stale[p] = false;
            let (lo, hi) = (self.offset[p], self.offset[p + 1]);
            acc.clear();
            acc.resize(hi - lo, [0.0; 3]);
            acc[0] = self.di[lo];
            let depth = self.depth[p];
            for l in 1..=depth {
                let n = 1usize << l;
                let (start, parent) = (level_offset(l), level_offset(l - 1));
                for y in 0..n {
                    for x in 0..n {
                        let i = start + y * n + x;
                        let up = acc[parent + (y / 2) * (n / 2) + x / 2];
                        let d = self.di[lo + i];
                        acc[i] = [up[0] + d[0], up[1] + d[1], up[2] + d[2]];
                    }
                }
            }
            let mut m = [0.0; 3];
            let leaves = lo + level_offset(depth)..hi;
            let pending = &acc[level_offset(depth)..];
            for ((&a, db), up) in self.area[leaves.clone()]
                .iter()
                .zip(&self.db[leaves])
                .zip(pending)
            {
                for k in 0..3 {
                    m[k] += (a * (db[k] + up[k])).abs();
                }
            }
            self.magnitude[p] = m;
        }
        self.magnitude_scratch = acc;
        let mut s = [0.0; 3];
        for m in &self.magnitude {
            add_assign(&mut s, *m);
        }
        s
    }

    /// Per channel, the sum over polygons of the magnitude of their unshot power.
    pub fn unshot_power_abs_rgb(&self) -> Rgb {
        let mut s = [0.0; 3];
        for u in &self.unshot_power {
            for k in 0..3 {
                s[k] += u[k].abs();
            }
        }
        s
    }

    pub fn unshot_power(&self) -> Rgb {
        let mut s = [0.0; 3];
        for &u in &self.unshot_power {
            add_assign(&mut s, u);
        }
        s
    }

    /// Power emitted by all polygons, `sum A E`.
    pub fn emitted_power(&self) -> Rgb {
        self.emitted
    }

    /// Power received by reflection so far, `sum A dI` over every addition.
    pub fn reflected_power(&self) -> Rgb {
        self.reflected
    }

    /// Emitted + reflected: what `sum A B` will be once everything is pushed. O(1).
    pub fn total_power(&self) -> Rgb {
        let mut t = self.emitted;
        add_assign(&mut t, self.reflected);
        t
    }

    /// `sum A B` over leaves plus pending `sum A dI` over all nodes, recomputed. O(nodes).
    pub fn total_power_exact(&self) -> Rgb {
        self.exact_sum(&self.b)
    }

    /// `sum A dB` over leaves plus pending `sum A dI` over all nodes, recomputed. O(nodes).
    pub fn unshot_power_exact(&self) -> Rgb {
        self.exact_sum(&self.db)
    }

    fn exact_sum(&self, leaf_values: &[Rgb]) -> Rgb {
        let mut s = [0.0; 3];
        for p in 0..self.polygon_count() {
            let (lo, hi) = (self.offset[p], self.offset[p + 1]);
            let leaf = lo + level_offset(self.depth[p]);
            for (&a, &v) in self.area[leaf..hi].iter().zip(&leaf_values[leaf..hi]) {
                add_assign(&mut s, scaled(a, v));
            }
            if self.dirty[p] {
                for i in lo..hi {
                    add_assign(&mut s, scaled(self.area[i], self.di[i]));
                }
            }
        }
        s
    }

    /// Ranks polygons for the shooter choice in groups: `groups[p]` is polygon `p`'s group,
    /// the same only for runs of adjacent polygons (the pieces of a cut polygon shot
    /// together). [`Hierarchy::choose_shooter`] then picks the group with the most unshot
    /// power and in it the polygon with the most. `None` ranks every polygon by itself.
    pub fn set_shooter_groups(&mut self, groups: Option<Vec<u32>>) -> Result<()> {
        if let Some(g) = &groups {
            let n = self.polygon_count();
            let adjacent = g.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1);
            if g.len() != n || !adjacent || g.first().is_some_and(|&f| f != 0) {
                return Err(Error::Mismatch(format!(
                    "shooter groups: {} entries for {n} polygons, or not numbered in order",
                    g.len()
                )));
            }
        }
        self.shooter_groups = groups;
        Ok(())
    }

    /// The polygon `choose_shooter` starts from and the scene's unshot power magnitude: the
    /// polygon (or, with groups, the group's polygon) with the highest priority.
    fn rank_polygons(&self, excluded: &[bool]) -> (Option<(usize, f64)>, f64) {
        let mut total = 0.0;
        let mut best: Option<(usize, f64)> = None;
        let out = |p: usize| excluded.get(p).copied().unwrap_or(false);
        let Some(groups) = &self.shooter_groups else {
            for (p, &u) in self.unshot_power.iter().enumerate() {
                let s = sum3(u);
                total += s.abs();
                let score = priority(s);
                if !out(p) && score > best.map_or(0.0, |b| b.1) {
                    best = Some((p, score));
                }
            }
            return (best, total);
        };
        let n = self.unshot_power.len();
        let mut p = 0;
        while p < n {
            let (mut q, mut sum) = (p, 0.0);
            let mut top = (p, f64::NEG_INFINITY);
            while q < n && groups[q] == groups[p] {
                let s = sum3(self.unshot_power[q]);
                total += s.abs();
                if !out(q) {
                    sum += s;
                    if priority(s) > top.1 {
                        top = (q, priority(s));
                    }
                }
                q += 1;
            }
            let score = priority(sum);
            if top.1 > f64::NEG_INFINITY && score > best.map_or(0.0, |b| b.1) {
                best = Some((top.0, score));
            }
            p = q;
        }
        (best, total)
    }

    /// Greedy shooter choice (docs/method.md, section 1.7): the polygon with the most unshot
    /// power (with shooter groups, [`Hierarchy::set_shooter_groups`], the strongest polygon of
    /// the group with the most), push-pulled if dirty, then down from its root into the child
    /// with the most unshot power while that child keeps at least `min_power_fraction` of the
    /// scene's unshot power and is at least `shooter_size` large. `None` when nothing is left
    /// to shoot.
    /// O(polygons + depth), plus the push-pull when the polygon is dirty.
    pub fn choose_shooter(&mut self) -> Option<Shooter> {
        self.choose_shooter_excluding(&[])
    }

    /// As [`Hierarchy::choose_shooter`], passing over the polygons `p` with `excluded[p]` (a
    /// batch's shooters already chosen; shorter than the polygons: the rest are not excluded).
    /// The scene's unshot power the thresholds scale with still counts them.
    pub fn choose_shooter_excluding(&mut self, excluded: &[bool]) -> Option<Shooter> {
        self.choose_shooter_after(excluded, None)
    }

    /// As [`Hierarchy::choose_shooter_excluding`], but while polygon `last` (the last shot's)
    /// still holds a strong node (at least `strong_fraction` of the scene's unshot power), that
    /// node is shot next, wherever its polygon ranks. A light shot as 16 nodes otherwise
    /// stopped ranking first after 15: with overshooting, each node shot leaves a debt, and the
    /// debts hid the last node's fresh power in the polygon's sum (on the Cornell box it waited
    /// 35 weak shots, whose overshoots counted its power as ambient).
    pub fn choose_shooter_after(
        &mut self,
        excluded: &[bool],
        last: Option<usize>,
    ) -> Option<Shooter> {
        // With overshooting, unshot power can be negative and must be shot too, but later:
        // a face that just overshot holds the largest negative residual, and shooting it at
        // once would cancel the overshoot exactly. Negative power is ranked at
        // NEGATIVE_PRIORITY of its magnitude, so positive arrivals cancel most of it first.
        let (best, total) = self.rank_polygons(excluded);
        let (p, _) = best?;
        if total.is_nan() || total <= 0.0 {
            return None;
        }
        let strong = self.settings.strong_fraction * total * (1.0 - 1e-9);
        let out = |q: usize| excluded.get(q).copied().unwrap_or(false);
        if let Some(q) = last.filter(|&q| q != p && !out(q) && strong > 0.0) {
            let s = self.descend(q, total);
            if sum3(s.power) >= strong {
                return Some(s);
            }
        }
        Some(self.descend(p, total))
    }

    /// The descent of [`Hierarchy::choose_shooter`] in polygon `p` (push-pulled first), with
    /// `total` the scene's unshot power the thresholds scale with.
    fn descend(&mut self, p: usize, total: f64) -> Shooter {
        let t0 = std::time::Instant::now();
        if !self.push_pull(p) {
            self.stats.push_pulls_skipped += 1;
        }
        self.push_pull_s += t0.elapsed().as_secs_f64();
        let threshold = self.settings.min_power_fraction * total;
        // "At least F" with room for rounding: a uniform light's children hold exactly 1/4^l
        // of its power, and the scale of the scene must not decide which side they fall on.
        let strong = self.settings.strong_fraction * total * (1.0 - 1e-9);
        let finest = self.settings.shooter_size / HierarchySettings::STRONG_SHOOTER_DIVISOR;
        let finest_near = self.settings.shooter_size / HierarchySettings::NEAR_SHOOTER_DIVISOR;
        let mut node = NodeId::ROOT;
        let mut near_levels = 0;
        while node.level < self.depth[p] {
            let mut pick: Option<(NodeId, f64, f64)> = None;
            for c in node.children() {
                let i = self.global_index(p, c);
                let power = priority(self.area[i] * sum3(self.db[i]));
                if pick.is_none_or(|b| power > b.1) {
                    pick = Some((c, power, self.area[i]));
                }
            }
            let Some((c, power, area)) = pick else { break };
            let size = area.sqrt();
            let below = size < self.settings.shooter_size
                && !(strong > 0.0 && power >= strong && size >= finest);
            let near = below
                && size >= finest_near
                && self
                    .near
                    .node_is_near(p, node, self.area[self.global_index(p, node)].sqrt());
            // A node too weak to split further is shot whole, unless its power is mostly
            // fresh power and debts cancelling: then the descent goes on to where they part.
            if (power < threshold && !self.mixed_signs(p, node)) || (below && !near) {
                break;
            }
            near_levels += u8::from(near);
            node = c;
        }
        let i = self.global_index(p, node);
        let (area, unshot) = (self.area[i], self.db[i]);
        Shooter {
            polygon: p,
            node,
            unshot,
            power: scaled(area, unshot),
            area,
            near_levels,
        }
    }

    /// Whether `node` of `p` holds unshot power of both signs that mostly cancels: its leaves'
    /// net power (per channel, magnitudes summed) under half their summed magnitudes. Shot
    /// whole, such a node would send the net from one point, and the fresh power of some
    /// leaves would pay the debts of others through the wrong transport. O(subtree).
    fn mixed_signs(&self, p: usize, node: NodeId) -> bool {
        let (mut net, mut mag) = ([0.0; 3], 0.0);
        for i in self.rows(p, node, self.depth[p]).flatten() {
            for (n, d) in net.iter_mut().zip(self.db[i]) {
                let q = self.area[i] * d;
                *n += q;
                mag += q.abs();
            }
        }
        net.iter().map(|x: &f64| x.abs()).sum::<f64>() < 0.5 * mag
    }

    /// The global indices of `node`'s descendants at `level` (at least the node's, at most its
    /// polygon's depth), one range per row of the level's grid.
    fn rows(
        &self,
        p: usize,
        node: NodeId,
        level: u8,
    ) -> impl Iterator<Item = std::ops::Range<usize>> {
        let s = level - node.level;
        let n = 1usize << level;
        let w = 1usize << s;
        let base = self.global_index(p, NodeId::ROOT) + level_offset(level);
        let (x0, y0) = ((node.x as usize) << s, (node.y as usize) << s);
        (y0..y0 + w).map(move |y| base + y * n + x0..base + y * n + x0 + w)
    }

    /// Where in `node` of `p` its unshot power lies: the parameter-space centroid `(u, v)` of
    /// its descendants three levels down (or its leaves, if fewer), each weighted by its
    /// positive unshot power `area * dB`. Where the descendant holding the
    /// centroid is dark (under a quarter of the brightest descendant's power density: a ring
    /// of light around a dark middle), the centre of the nearest bright descendant instead.
    /// `None` when no descendant holds positive power. For a uniform node it is the node's
    /// centre; for a node partly under a block, or around a lamp hanging just below it (its
    /// hidden part dark), it moves out into the lit part, which is where the shot comes from.
    pub fn power_centroid(&self, p: usize, node: NodeId) -> Option<(f64, f64)> {
        let level = (node.level + 3).min(self.depth[p]);
        let s = level - node.level;
        let (mut w, mut u, mut v, mut brightest) = (0.0, 0.0, 0.0, 0.0f64);
        let sub = |dx: u32, dy: u32| NodeId::new(level, (node.x << s) + dx, (node.y << s) + dy);
        let centre = |c: NodeId| {
            let (u0, v0, u1, v1) = c.uv_rect();
            (0.5 * (u0 + u1), 0.5 * (v0 + v1))
        };
        let side = 1u32 << s;
        // The power of the node's sign: a node paying back a debt shoots it from where the
        // debt lies, not from where fresh power beside it does.
        let sign = if sum3(self.db[self.global_index(p, node)]) < 0.0 {
            -1.0
        } else {
            1.0
        };
        for dy in 0..side {
            for dx in 0..side {
                let c = sub(dx, dy);
                let i = self.global_index(p, c);
                let db = sign * sum3(self.db[i]);
                let power = self.area[i] * db;
                if power > 0.0 {
                    let (cu, cv) = centre(c);
                    w += power;
                    u += power * cu;
                    v += power * cv;
                    brightest = brightest.max(db);
                }
            }
        }
        if w <= 0.0 {
            return None;
        }
        let (u, v) = (u / w, v / w);
        let bright = |c: NodeId| sign * sum3(self.db[self.global_index(p, c)]) >= 0.25 * brightest;
        // The descendant holding (u, v): its index along each axis inside the node.
        let (nu0, nv0, nu1, nv1) = node.uv_rect();
        let at = |t: f64, t0: f64, t1: f64| {
            (((t - t0) / (t1 - t0) * f64::from(side)) as u32).min(side - 1)
        };
        if bright(sub(at(u, nu0, nu1), at(v, nv0, nv1))) {
            return Some((u, v));
        }
        let mut best: Option<(f64, (f64, f64))> = None;
        for dy in 0..side {
            for dx in 0..side {
                let c = sub(dx, dy);
                if !bright(c) {
                    continue;
                }
                let (cu, cv) = centre(c);
                let d = (cu - u).powi(2) + (cv - v).powi(2);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, (cu, cv)));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// The shooter's unshot radiosity has left: `dB = 0` on `node` and its subtree, its
    /// ancestors re-pulled, `p`'s unshot power reduced. Returns the power removed (sum of the
    /// subtree's leaf `area * dB`). O(subtree + level). Leaves `dI` and the dirty flag alone.
    pub fn mark_shot(&mut self, p: usize, node: NodeId) -> Rgb {
        self.mark_shot_leaving(p, node, [0.0; 3])
    }

    /// As [`Hierarchy::mark_shot`], but the node's subtree keeps the uniform unshot radiosity
    /// `residual` (negative after an overshooting shot: the excess shot ahead of time).
    pub fn mark_shot_leaving(&mut self, p: usize, node: NodeId, residual: Rgb) -> Rgb {
        self.magnitude_stale[p] = true;
        let depth = self.depth[p];
        let root = self.global_index(p, NodeId::ROOT);
        let _ = self.global_index(p, node); // checks the level
        let mut removed = [0.0; 3];
        for l in node.level..=depth {
            for i in self.rows(p, node, l).flatten() {
                if l == depth {
                    add_assign(&mut removed, scaled(self.area[i], self.db[i]));
                    add_assign(&mut removed, scaled(-self.area[i], residual));
                }
                self.db[i] = residual;
            }
        }
        let mut c = node;
        while let Some(par) = c.parent() {
            let kids = par.children().map(|k| root + k.local_index());
            let j = root + par.local_index();
            self.db[j] = weighted_mean(
                self.area[j],
                kids.map(|i| self.area[i]),
                kids.map(|i| self.db[i]),
            );
            c = par;
        }
        if self.dirty[p] {
            let plain = residual == [0.0; 3];
            for (u, r) in self.unshot_power[p].iter_mut().zip(removed) {
                *u = if plain { (*u - r).max(0.0) } else { *u - r };
            }
        } else {
            // Nothing pending: the pulled root is the polygon's unshot power, without the drift
            // that repeated subtraction would accumulate (and exactly 0 once the root is shot).
            self.unshot_power[p] = scaled(self.area[root], self.db[root]);
        }
        removed
    }

    /// Per object of `scene`: name, area and area-weighted mean leaf radiosity. Call
    /// `push_pull_all` first.
    pub fn object_means(&self, scene: &Scene) -> Vec<(String, f64, Rgb)> {
        let n = scene.object_count();
        let mut acc = vec![(0.0, [0.0; 3]); n];
        for (p, poly) in scene.polygons.iter().enumerate().take(self.polygon_count()) {
            let (lo, hi) = (self.offset[p], self.offset[p + 1]);
            let entry = &mut acc[poly.object];
            for i in lo + level_offset(self.depth[p])..hi {
                entry.0 += self.area[i];
                add_assign(&mut entry.1, scaled(self.area[i], self.b[i]));
            }
        }
        acc.into_iter()
            .enumerate()
            .map(|(o, (a, s))| {
                let name = scene
                    .objects
                    .get(o)
                    .cloned()
                    .unwrap_or_else(|| format!("object {o}"));
                let mean = if a > 0.0 {
                    scaled(1.0 / a, s)
                } else {
                    [0.0; 3]
                };
                (name, a, mean)
            })
            .collect()
    }
}

/// Saving and restoring the state a solve leaves in the hierarchies ([`crate::solution`]).
impl Hierarchy {
    /// Everything a later [`Hierarchy::restore_state`] needs to continue exactly where this
    /// hierarchy stands: per node `B`, `dB` and pending `dI`, per polygon its unshot power,
    /// dirty flag and unpushed levels, the reflected total and the counters. Areas and the
    /// emitted power are not included: they follow from the scene.
    pub fn export_state(&self) -> crate::solution::HierarchyState {
        crate::solution::HierarchyState {
            depth: self.depth.clone(),
            b: self.b.clone(),
            db: self.db.clone(),
            di: self.di.clone(),
            unshot_power: self.unshot_power.clone(),
            dirty: self.dirty.clone(),
            unpushed_levels: self.unpushed_levels.clone(),
            reflected: self.reflected,
            stats: self.stats,
            push_pull_s: self.push_pull_s,
        }
    }

    /// Replaces this hierarchy's state by `state` (from [`Hierarchy::export_state`] of a
    /// hierarchy of the same scene and settings). [`Error::Mismatch`] names the first polygon
    /// whose depth differs, or the array whose length does, and leaves `self` unchanged.
    pub fn restore_state(&mut self, state: crate::solution::HierarchyState) -> Result<()> {
        if state.depth.len() != self.depth.len() {
            return Err(Error::Mismatch(format!(
                "{} polygons in the saved hierarchy, {} here",
                state.depth.len(),
                self.depth.len()
            )));
        }
        if let Some(p) = (0..self.depth.len()).find(|&p| state.depth[p] != self.depth[p]) {
            return Err(Error::Mismatch(format!(
                "polygon {p} has depth {} in the saved hierarchy, {} here",
                state.depth[p], self.depth[p]
            )));
        }
        let nodes = self.area.len();
        let count = self.depth.len();
        for (what, len, want) in [
            ("B", state.b.len(), nodes),
            ("dB", state.db.len(), nodes),
            ("dI", state.di.len(), nodes),
            ("unshot power", state.unshot_power.len(), count),
            ("dirty flags", state.dirty.len(), count),
            ("unpushed levels", state.unpushed_levels.len(), count),
        ] {
            if len != want {
                return Err(Error::Mismatch(format!(
                    "the saved {what} has {len} entries, the hierarchy {want}"
                )));
            }
        }
        self.b = state.b;
        self.db = state.db;
        self.di = state.di;
        self.unshot_power = state.unshot_power;
        self.dirty = state.dirty;
        self.unpushed_levels = state.unpushed_levels;
        self.reflected = state.reflected;
        self.stats = state.stats;
        self.push_pull_s = state.push_pull_s;
        self.magnitude_stale.fill(true);
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic xorshift so the tests need no dependency.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
    }

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    fn settings(patch_size: f64, max_level: u8) -> HierarchySettings {
        HierarchySettings {
            patch_size,
            max_level,
            shooter_size: 0.0,
            min_power_fraction: 0.0,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            leave_out: true,
            max_aspect: 0.0,
        }
    }

    /// A unit emitter in z = 0 facing +z (emission 1, reflectance 0.5) and settings that give
    /// it depth 3 (8 x 8 leaves) and shoot any node: the tests' uniform node.
    pub(crate) fn unit_emitter() -> (Scene, HierarchySettings) {
        let square = Polygon::new(
            &[
                v(0.0, 0.0, 0.0),
                v(1.0, 0.0, 0.0),
                v(1.0, 1.0, 0.0),
                v(0.0, 1.0, 0.0),
            ],
            [0.5; 3],
            [1.0; 3],
            0,
        );
        let scene = Scene::from_polygons("square", vec![square], vec!["s".into()]);
        (scene, settings(1.0 / 8.0, 10))
    }

    /// A non-rectangular emitting quad and a reflecting triangle.
    fn quad_and_triangle() -> Scene {
        let quad = Polygon::new(
            &[
                v(0.0, 0.0, 0.0),
                v(3.0, 0.0, 0.0),
                v(2.0, 2.0, 0.0),
                v(0.0, 1.0, 0.0),
            ],
            [0.5, 0.6, 0.7],
            [1.0, 2.0, 3.0],
            0,
        );
        let tri = Polygon::new(
            &[v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.5), v(0.3, 2.0, 1.2)],
            [0.8, 0.4, 0.2],
            [0.0; 3],
            1,
        );
        Scene::from_polygons("t", vec![quad, tri], vec!["quad".into(), "tri".into()])
    }

    fn random_node(h: &Hierarchy, p: usize, rng: &mut Rng) -> NodeId {
        let level = rng.below(u64::from(h.depth(p)) + 1) as u8;
        let n = 1u64 << level;
        NodeId::new(level, rng.below(n) as u32, rng.below(n) as u32)
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
    }

    fn leaf_sum(h: &Hierarchy, p: usize, f: impl Fn(&Hierarchy, usize, NodeId) -> Rgb) -> Rgb {
        let mut s = [0.0; 3];
        let l = h.depth(p);
        for pos in 0..1u32 << (2 * l) {
            let n = NodeId::from_position(l, pos);
            add_assign(&mut s, scaled(h.area(p, n), f(h, p, n)));
        }
        s
    }

    #[test]
    fn leaf_magnitudes_see_the_debt_and_the_fresh_power_a_polygon_sum_cancels() {
        // The unit emitter (8 x 8 leaves of 1/64, unshot radiosity 1): its quarter (1, 0, 0)
        // shot with a residual of -3 (an overshoot's debt), then +1 received on the opposite
        // quarter (1, 1, 1) and +0.5 pending on the root. Per leaf: the shot quarter
        // -3 + 0.5, the other two 1 + 0.5, the receiving one 1 + 1 + 0.5. The polygon's sum,
        // (-2.5 + 1.5 + 1.5 + 2.5) / 4 = 0.75, cancels most of the debt; the leaves'
        // magnitudes add to (2.5 + 1.5 + 1.5 + 2.5) / 4 = 2.
        let (scene, s) = unit_emitter();
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(h.leaf_unshot_magnitude(), [1.0; 3]);
        h.mark_shot_leaving(0, NodeId::new(1, 0, 0), [-3.0; 3]);
        h.add_unpushed(0, NodeId::new(1, 1, 1), [1.0; 3]);
        h.add_unpushed(0, NodeId::ROOT, [0.5; 3]);
        for k in 0..3 {
            assert!(rel(h.unshot_power_abs_rgb()[k], 0.75) < 1e-12);
            assert!(rel(h.leaf_unshot_magnitude()[k], 2.0) < 1e-12);
        }
        // After the push-pull (the pending dI now in the leaves' dB), +1 more on the shot
        // quarter: its leaves -1.5, the sum 1, the magnitudes 1.75.
        h.push_pull(0);
        h.add_unpushed(0, NodeId::new(1, 0, 0), [1.0; 3]);
        assert!(rel(h.unshot_power_abs_rgb()[0], 1.0) < 1e-12);
        assert!(rel(h.leaf_unshot_magnitude()[0], 1.75) < 1e-12);
    }

    #[test]
    fn push_pull_conserves_area_weighted_radiosity() {
        let scene = quad_and_triangle();
        let mut h = Hierarchy::new(&scene, &settings(0.1, 10)).unwrap();
        assert!(
            h.depth(0) >= 4 && h.depth(1) >= 4,
            "depths {} {}",
            h.depth(0),
            h.depth(1)
        );
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for p in 0..2 {
            let before = leaf_sum(&h, p, Hierarchy::radiosity);
            let mut expected = before;
            for _ in 0..200 {
                let node = random_node(&h, p, &mut rng);
                let d = [rng.unit(), 2.0 * rng.unit(), 0.5 * rng.unit()];
                add_assign(&mut expected, scaled(h.area(p, node), d));
                h.add_unpushed(p, node, d);
            }
            assert!(h.is_dirty(p));
            assert!(h.push_pull(p));
            assert!(!h.is_dirty(p));
            let after = leaf_sum(&h, p, Hierarchy::radiosity);
            let root_area = h.area(p, NodeId::ROOT);
            let root_b = h.radiosity(p, NodeId::ROOT);
            for k in 0..3 {
                // 1e-12: only summation rounding over a few thousand terms (~1e-16 each) differs.
                assert!(
                    rel(after[k], expected[k]) < 1e-12,
                    "p{p} k{k}: {} vs {}",
                    after[k],
                    expected[k]
                );
                assert!(
                    rel(root_b[k] * root_area, after[k]) < 1e-12,
                    "root mean p{p} k{k}"
                );
            }
            // Every internal node is the area-weighted mean of its children; dI is gone.
            for level in 0..=h.depth(p) {
                for pos in 0..1u32 << (2 * level) {
                    let n = NodeId::from_position(level, pos);
                    assert_eq!(h.unpushed(p, n), [0.0; 3]);
                    if level < h.depth(p) {
                        let mut s = [0.0; 3];
                        for c in n.children() {
                            add_assign(&mut s, scaled(h.area(p, c), h.radiosity(p, c)));
                        }
                        let mean = scaled(h.area(p, n), h.radiosity(p, n));
                        for (sk, mk) in s.into_iter().zip(mean) {
                            // 1e-12: one division and four products of rounding.
                            assert!(rel(sk, mk) < 1e-12);
                        }
                    }
                }
            }
            // Leaf areas sum to the polygon's area; 1e-12: rounding of 4^depth leaf areas.
            assert!(rel(root_area, scene.polygons[p].area) < 1e-12);
        }
        // The running total agrees with the recomputation; 1e-12 as above.
        let (t, e) = (h.total_power(), h.total_power_exact());
        for k in 0..3 {
            assert!(rel(t[k], e[k]) < 1e-12, "{t:?} vs {e:?}");
        }
    }

    #[test]
    fn node_areas_match_node_geometry() {
        let scene = quad_and_triangle();
        let h = Hierarchy::new(&scene, &settings(0.3, 10)).unwrap();
        for (p, poly) in scene.polygons.iter().enumerate() {
            for level in 0..=h.depth(p) {
                for pos in 0..1u32 << (2 * level) {
                    let n = NodeId::from_position(level, pos);
                    // Internal areas are sums of leaf areas; 1e-12 covers that rounding.
                    assert!(rel(h.area(p, n), n.area(poly)) < 1e-12, "p{p} {n:?}");
                }
            }
        }
    }

    #[test]
    fn add_unpushed_keeps_unshot_power_current() {
        let scene = quad_and_triangle();
        let mut h = Hierarchy::new(&scene, &settings(0.1, 10)).unwrap();
        let mut rng = Rng(12345);
        for round in 0..3 {
            for _ in 0..300 {
                let p = rng.below(2) as usize;
                let node = random_node(&h, p, &mut rng);
                h.add_unpushed(p, node, [rng.unit(), rng.unit(), rng.unit()]);
            }
            let (fast, exact) = (h.unshot_power(), h.unshot_power_exact());
            for k in 0..3 {
                // 1e-12: the O(1) sum and the recomputation differ only in summation order.
                assert!(
                    rel(fast[k], exact[k]) < 1e-12,
                    "round {round}: {fast:?} vs {exact:?}"
                );
            }
            h.push_pull_all();
            for p in 0..2 {
                let recomputed = leaf_sum(&h, p, Hierarchy::unshot);
                let kept = h.polygon_unshot_power(p);
                for k in 0..3 {
                    // 1e-12: as above.
                    assert!(
                        rel(kept[k], recomputed[k]) < 1e-12,
                        "p{p}: {kept:?} vs {recomputed:?}"
                    );
                    assert!(rel(fast[k], h.unshot_power()[k]) < 1e-12);
                }
            }
        }
    }

    #[test]
    fn depth_rule_follows_size_material_and_limit() {
        let square = |side: f64, rho: f64, e: f64| {
            Polygon::new(
                &[
                    v(0.0, 0.0, 0.0),
                    v(side, 0.0, 0.0),
                    v(side, side, 0.0),
                    v(0.0, side, 0.0),
                ],
                [rho; 3],
                [e; 3],
                0,
            )
        };
        let s = settings(1.0, 10);
        // side / patch = 8 -> 3 levels; 2 -> 1; 1 -> 0; 5 -> ceil(log2 5) = 3.
        assert_eq!(s.depth_for(&square(8.0, 0.5, 0.0)), 3);
        assert_eq!(s.depth_for(&square(2.0, 0.5, 0.0)), 1);
        assert_eq!(s.depth_for(&square(1.0, 0.5, 0.0)), 0);
        assert_eq!(s.depth_for(&square(0.01, 0.5, 0.0)), 0);
        assert_eq!(s.depth_for(&square(5.0, 0.5, 0.0)), 3);
        // Black non-emitters can neither shoot nor receive; black emitters still shoot.
        assert_eq!(s.depth_for(&square(8.0, 0.0, 0.0)), 0);
        assert_eq!(s.depth_for(&square(8.0, 0.0, 1.0)), 3);
        // The limit clamps.
        assert_eq!(s.depth_for(&square(1e6, 0.5, 0.0)), 10);
        assert_eq!(settings(1.0, 2).depth_for(&square(8.0, 0.5, 0.0)), 2);

        let scene = Scene::from_polygons(
            "d",
            vec![
                square(8.0, 0.5, 0.0),
                square(2.0, 0.5, 0.0),
                square(8.0, 0.0, 0.0),
            ],
            vec!["o".into()],
        );
        let h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(
            (h.depth(0), h.depth(1), h.depth(2), h.max_depth()),
            (3, 1, 0, 3)
        );
        assert_eq!(h.node_count(), tree_size(3) + tree_size(1) + 1);
        assert_eq!(h.leaf_count(), 64 + 4 + 1);
        assert_eq!(h.offset(1), tree_size(3));
        assert_eq!(h.global_index(2, NodeId::ROOT), tree_size(3) + tree_size(1));
        assert_eq!(h.leaves(0).count(), 64);
        let means = h.object_means(&scene);
        assert_eq!(means.len(), 1);
        // 1e-12: leaf-area summation rounding.
        assert!(rel(means[0].1, 64.0 + 4.0 + 64.0) < 1e-12);
    }

    /// A 1x1 emitter under a 4x4 reflecting ceiling... facing down onto a 4x4 floor.
    fn room() -> Scene {
        let light = Polygon::new(
            &[
                v(1.5, 1.5, 2.0),
                v(1.5, 2.5, 2.0),
                v(2.5, 2.5, 2.0),
                v(2.5, 1.5, 2.0),
            ],
            [0.0; 3],
            [10.0; 3],
            0,
        );
        let floor = Polygon::new(
            &[
                v(0.0, 0.0, 0.0),
                v(4.0, 0.0, 0.0),
                v(4.0, 4.0, 0.0),
                v(0.0, 4.0, 0.0),
            ],
            [0.5; 3],
            [0.0; 3],
            1,
        );
        Scene::from_polygons(
            "room",
            vec![light, floor],
            vec!["light".into(), "floor".into()],
        )
    }

    #[test]
    fn shooter_starts_on_the_emitter_and_descends_while_children_are_large() {
        let scene = room();
        let s = HierarchySettings {
            patch_size: 1.0 / 16.0,
            max_level: 10,
            shooter_size: 0.2,
            min_power_fraction: 0.0,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            leave_out: true,
            max_aspect: 0.0,
        };
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(h.depth(0), 4);
        let sh = h.choose_shooter().unwrap();
        assert_eq!(sh.polygon, 0);
        // Sizes 1, 0.5, 0.25 are >= 0.2; 0.125 is not: stops at level 2.
        assert_eq!(sh.node.level, 2);
        assert_eq!(sh.unshot, [10.0; 3]);
        // 1e-12: node area from mapped corners.
        assert!(rel(sh.area, 1.0 / 16.0) < 1e-12);
        assert!(rel(sh.power[0], 10.0 / 16.0) < 1e-12);

        // A power threshold above a quarter of the total keeps the shooter at the root.
        let mut h2 = Hierarchy::new(
            &scene,
            &HierarchySettings {
                min_power_fraction: 0.3,
                leave_out: true,
                ..s.clone()
            },
        )
        .unwrap();
        assert_eq!(h2.choose_shooter().unwrap().node, NodeId::ROOT);
    }

    /// The power centroid: a uniform node's centre; with one quadrant shot, the centroid of
    /// the other three; with the middle shot (a lamp's dark footprint in a ceiling), the
    /// nearest bright descendant's centre, not the dark middle.
    #[test]
    fn the_power_centroid_moves_out_of_the_dark_part() {
        let (scene, s) = unit_emitter();
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(h.depth(0), 3);
        let close =
            |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12;
        assert!(close(
            h.power_centroid(0, NodeId::ROOT).unwrap(),
            (0.5, 0.5)
        ));
        h.mark_shot(0, NodeId::new(1, 0, 0));
        let c = h.power_centroid(0, NodeId::ROOT).unwrap();
        assert!(close(c, (7.0 / 12.0, 7.0 / 12.0)), "{c:?}");
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        for (x, y) in [(1, 1), (2, 1), (1, 2), (2, 2)] {
            h.mark_shot(0, NodeId::new(2, x, y));
        }
        let (u, v) = h.power_centroid(0, NodeId::ROOT).unwrap();
        let outside = |t: f64| !(0.25..=0.75).contains(&t);
        assert!(outside(u) || outside(v), "({u}, {v}) in the dark middle");
        let d = ((u - 0.5).powi(2) + (v - 0.5).powi(2)).sqrt();
        assert!(
            (d - (0.3125f64.powi(2) + 0.0625f64.powi(2)).sqrt()).abs() < 1e-12,
            "{d}"
        );
        // Nothing left: no centroid.
        h.mark_shot(0, NodeId::ROOT);
        assert!(h.power_centroid(0, NodeId::ROOT).is_none());
    }

    /// A node paying back a debt shoots from where the debt lies: a quadrant owing 1 and a
    /// corner holding fresh 0.5 give the quadrant's centre (before, the fresh corner's, so the
    /// debt went out through the corner's transport).
    #[test]
    fn a_negative_nodes_power_centroid_is_where_its_debt_lies() {
        let (scene, s) = unit_emitter();
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        h.mark_shot(0, NodeId::ROOT);
        h.mark_shot_leaving(0, NodeId::new(1, 0, 0), [-1.0; 3]);
        h.mark_shot_leaving(0, NodeId::new(2, 3, 3), [0.5; 3]);
        assert!(h.unshot(0, NodeId::ROOT)[0] < 0.0);
        let (u, v) = h.power_centroid(0, NodeId::ROOT).unwrap();
        assert!(
            (u - 0.25).abs() < 1e-12 && (v - 0.25).abs() < 1e-12,
            "({u}, {v})"
        );
        // The positive node's centroid is still its fresh power's.
        let (u, v) = h.power_centroid(0, NodeId::new(1, 1, 1)).unwrap();
        assert!(
            (u - 0.875).abs() < 1e-12 && (v - 0.875).abs() < 1e-12,
            "({u}, {v})"
        );
    }

    /// A node whose children are each under the power threshold is shot whole, unless its
    /// power is fresh power and debts cancelling: then the descent goes past it. Here the root
    /// holds +5 and -4.9 side by side in one quadrant and a uniform 0.1 in another; its net is
    /// 1/20 of its leaves' magnitudes. The old rule shot the root, sending the net from one
    /// point; now the uniform quadrant is shot by itself, and the cancelling pair later apart.
    #[test]
    fn a_node_whose_fresh_power_and_debts_cancel_is_not_shot_whole() {
        let (scene, _) = unit_emitter();
        let s = HierarchySettings {
            shooter_size: 0.01,
            min_power_fraction: 0.9,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            ..unit_emitter().1
        };
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        h.mark_shot(0, NodeId::ROOT);
        h.mark_shot_leaving(0, NodeId::new(2, 0, 0), [5.0; 3]);
        h.mark_shot_leaving(0, NodeId::new(2, 1, 0), [-4.9; 3]);
        h.mark_shot_leaving(0, NodeId::new(1, 1, 1), [0.1; 3]);
        let sh = h.choose_shooter().unwrap();
        assert_eq!(sh.node, NodeId::new(1, 1, 1));
        assert!(rel(sh.unshot[0], 0.1) < 1e-12);
        // Without the debt the same power distribution (a net of 0.1 / 16 in the first
        // quadrant, held uniformly) is shot whole at the root, as before.
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        h.mark_shot(0, NodeId::ROOT);
        h.mark_shot_leaving(0, NodeId::new(2, 0, 0), [0.1; 3]);
        h.mark_shot_leaving(0, NodeId::new(1, 1, 1), [0.1; 3]);
        assert_eq!(h.choose_shooter().unwrap().node, NodeId::ROOT);
    }

    /// A light shot as its four quadrants, three of them shot with an overshoot's debt left
    /// behind: its sum (3 of 30 unshot) ranks below the floor's (4.8), but its last quadrant
    /// (7.5) is still strong, so after a shot of the light that quadrant goes next; after a shot
    /// of the floor, with the strong rule off, or once the quadrant is no longer strong, the
    /// ranked choice stands.
    #[test]
    fn the_last_shots_polygon_goes_on_while_it_holds_a_strong_node() {
        let scene = room();
        let s = HierarchySettings {
            patch_size: 1.0 / 16.0,
            max_level: 10,
            shooter_size: 0.6,
            min_power_fraction: 0.0,
            strong_fraction: 0.3,
            near_fraction: 0.0,
            leave_out: true,
            max_aspect: 0.0,
        };
        let state = |s: &HierarchySettings, floor: f64| {
            let mut h = Hierarchy::new(&scene, s).unwrap();
            for (x, y) in [(0, 0), (1, 0), (0, 1)] {
                h.mark_shot_leaving(0, NodeId::new(1, x, y), [-2.0; 3]);
            }
            h.mark_shot_leaving(1, NodeId::ROOT, [floor; 3]);
            h
        };
        let mut h = state(&s, 0.1);
        assert!(rel(sum3(h.polygon_unshot_power(0)), 3.0) < 1e-12);
        assert!(rel(sum3(h.polygon_unshot_power(1)), 4.8) < 1e-12);
        assert_eq!(h.choose_shooter_excluding(&[]).unwrap().polygon, 1);
        let sh = h.choose_shooter_after(&[], Some(0)).unwrap();
        assert_eq!((sh.polygon, sh.node), (0, NodeId::new(1, 1, 1)));
        assert!(rel(sum3(sh.power), 7.5) < 1e-12);
        assert_eq!(h.choose_shooter_after(&[], Some(1)).unwrap().polygon, 1);
        // Excluded (chosen in the same batch): passed over.
        assert_eq!(h.choose_shooter_after(&[true], Some(0)).unwrap().polygon, 1);
        let off = HierarchySettings {
            strong_fraction: 0.0,
            ..s.clone()
        };
        assert_eq!(
            state(&off, 0.1)
                .choose_shooter_after(&[], Some(0))
                .unwrap()
                .polygon,
            1
        );
        // A floor of 48: 7.5 is under 0.3 of the 51 unshot.
        assert_eq!(
            state(&s, 1.0)
                .choose_shooter_after(&[], Some(0))
                .unwrap()
                .polygon,
            1
        );
    }

    /// A unit emitting floor with a wall standing on it at x = 0.02 (facing +x), shooter size
    /// 0.5: the first level-1 node, centred 0.23 from the wall (under half its size), is near
    /// at fraction 1 and goes on to level 2 (0.25, half the shooter size), and no further
    /// however near; at fraction 0.4 it is still near, as the wall's plane crosses it (within
    /// twice 0.4 of its sizes: the strip x < 0.02 lies behind the wall); at 0.2 it is not near;
    /// a level-1 node in the far column never is.
    #[test]
    fn a_near_shooter_descends_below_the_shooter_size_to_half_of_it() {
        let floor = unit_emitter().0.polygons[0].clone();
        let wall = Polygon::new(
            &[
                v(0.02, 0.0, 0.0),
                v(0.02, 1.0, 0.0),
                v(0.02, 1.0, 1.0),
                v(0.02, 0.0, 1.0),
            ],
            [0.5; 3],
            [0.0; 3],
            1,
        );
        assert!(wall.normal.x > 0.0);
        let scene = Scene::from_polygons("corner", vec![floor, wall], vec!["f".into(), "w".into()]);
        let s = HierarchySettings {
            shooter_size: 0.5,
            near_fraction: 1.0,
            ..settings(1.0 / 16.0, 10)
        };
        let first = |near_fraction: f64| {
            let mut h = Hierarchy::new(
                &scene,
                &HierarchySettings {
                    near_fraction,
                    ..s.clone()
                },
            )
            .unwrap();
            h.choose_shooter().unwrap().node
        };
        // Uniform power: the descent takes the first child, (0, 0), by the wall.
        assert_eq!(first(0.0), NodeId::new(1, 0, 0));
        assert_eq!(first(0.2), NodeId::new(1, 0, 0));
        assert_eq!(first(0.4), NodeId::new(2, 0, 0));
        assert_eq!(first(1.0), NodeId::new(2, 0, 0));
        assert_eq!(first(100.0), NodeId::new(2, 0, 0));
        // The far column: node (1, 0) at level 1 is centred 0.75 from the wall.
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        let node = h.choose_shooter().unwrap().node;
        assert_eq!(node, NodeId::new(2, 0, 0));
        h.mark_shot(0, NodeId::new(1, 0, 0));
        h.mark_shot(0, NodeId::new(1, 0, 1));
        assert_eq!(h.choose_shooter().unwrap().node, NodeId::new(1, 1, 0));
    }

    #[test]
    fn a_strong_shooter_descends_below_the_shooter_size_to_a_quarter_of_it() {
        // The light (1 x 1, depth 4) holds all the unshot power; shooter size 0.2 stops the
        // plain descent at level 2 (0.25). A level-l child holds 4^-l of the power, so a strong
        // fraction just below 1/64 admits level 3 (0.125 >= 0.05, a quarter of 0.2), just below
        // 1/256 level 4 (0.0625), the light's leaves; 1/16 admits nothing below level 2.
        let scene = room();
        let s = HierarchySettings {
            patch_size: 1.0 / 16.0,
            max_level: 10,
            shooter_size: 0.2,
            min_power_fraction: 0.0,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            leave_out: true,
            max_aspect: 0.0,
        };
        let with = |changes: HierarchySettings| Hierarchy::new(&scene, &changes).unwrap();
        for (fraction, level) in [(0.0, 2), (1.0 / 16.0, 2), (0.9 / 64.0, 3), (0.9 / 256.0, 4)] {
            let mut h = with(HierarchySettings {
                strong_fraction: fraction,
                near_fraction: 0.0,
                ..s.clone()
            });
            let sh = h.choose_shooter().unwrap();
            assert_eq!(
                (sh.polygon, sh.node.level),
                (0, level),
                "fraction {fraction}"
            );
        }
        // Never below a quarter of the shooter size: at 0.4 the quarter is 0.1, so level 3
        // (0.125) is the finest however strong the children.
        let mut h = with(HierarchySettings {
            shooter_size: 0.4,
            strong_fraction: 1.0 / 1024.0,
            near_fraction: 0.0,
            ..s.clone()
        });
        assert_eq!(h.choose_shooter().unwrap().node.level, 3);
        // The fraction is of the scene's unshot power: with the floor holding 9 (the light
        // 10, still chosen first), a level-3 child's 10/64 is below 0.9/64 of 19.
        let mut h = with(HierarchySettings {
            strong_fraction: 0.9 / 64.0,
            near_fraction: 0.0,
            ..s.clone()
        });
        h.add_unpushed(1, NodeId::ROOT, [9.0 / 16.0; 3]);
        let sh = h.choose_shooter().unwrap();
        assert_eq!((sh.polygon, sh.node.level), (0, 2));
    }

    #[test]
    fn shooter_descends_into_the_child_with_most_unshot_power() {
        let scene = room();
        let mut h = Hierarchy::new(&scene, &settings(0.25, 10)).unwrap();
        h.mark_shot(0, NodeId::ROOT);
        assert_eq!(h.unshot_power(), [0.0; 3]);
        assert!(h.choose_shooter().is_none());
        // Light received on one floor leaf and, weaker, on a coarse node elsewhere.
        let hot = NodeId::new(4, 13, 2);
        h.add_unpushed(1, hot, [100.0; 3]);
        h.add_unpushed(1, NodeId::new(1, 0, 1), [1.0; 3]);
        let sh = h.choose_shooter().unwrap();
        assert_eq!((sh.polygon, sh.node), (1, hot));
        assert_eq!(h.stats().push_pulls, 1);
    }

    #[test]
    fn mark_shot_zeroes_the_subtree_and_skips_repeated_push_pulls() {
        let scene = room();
        let s = HierarchySettings {
            patch_size: 1.0 / 16.0,
            max_level: 10,
            shooter_size: 0.2,
            min_power_fraction: 0.0,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            leave_out: true,
            max_aspect: 0.0,
        };
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        // The floor receives first, so the light's polygon stays clean.
        h.add_unpushed(1, NodeId::new(2, 1, 1), [0.01; 3]);
        let before = h.unshot_power();
        let sh = h.choose_shooter().unwrap();
        assert_eq!(sh.polygon, 0);
        let st = h.stats();
        assert_eq!((st.push_pulls, st.push_pulls_skipped), (0, 1));
        let removed = h.mark_shot(sh.polygon, sh.node);
        let after = h.unshot_power();
        for k in 0..3 {
            // 1e-12: leaf sums versus the node's pulled value, and the root re-pull.
            assert!(rel(removed[k], sh.power[k]) < 1e-12);
            assert!(
                rel(before[k] - after[k], sh.power[k]) < 1e-12,
                "{before:?} {after:?} {sh:?}"
            );
        }
        // Subtree zeroed, the rest untouched, ancestors re-pulled.
        let d = h.depth(0);
        for level in sh.node.level..=d {
            for pos in 0..1u32 << (2 * level) {
                let n = NodeId::from_position(level, pos);
                let inside = n.ancestor(sh.node.level) == sh.node;
                assert_eq!(
                    h.unshot(0, n),
                    if inside { [0.0; 3] } else { [10.0; 3] },
                    "{n:?}"
                );
                assert_eq!(h.radiosity(0, n), [10.0; 3]);
            }
        }
        // 1e-12: the pulled root is 15/16 of the emission up to rounding.
        assert!(rel(h.unshot(0, NodeId::ROOT)[0], 10.0 * 15.0 / 16.0) < 1e-12);
        // Consecutive shots from the same clean polygon: no further push-pull, other nodes chosen.
        let sh2 = h.choose_shooter().unwrap();
        assert_eq!(sh2.polygon, 0);
        assert_ne!(sh2.node, sh.node);
        h.mark_shot(0, sh2.node);
        let st = h.stats();
        assert_eq!((st.push_pulls, st.push_pulls_skipped), (0, 2));
        // After all 16 level-2 nodes are shot the light is exactly exhausted; the floor is next.
        for _ in 2..16 {
            let s = h.choose_shooter().unwrap();
            assert_eq!(s.polygon, 0);
            h.mark_shot(0, s.node);
        }
        assert_eq!(h.polygon_unshot_power(0), [0.0; 3]);
        let s = h.choose_shooter().unwrap();
        assert_eq!(s.polygon, 1);
        assert_eq!(h.stats().push_pulls, 1);
        // Emitted + reflected is unchanged by shooting; 1e-12: summation rounding.
        h.push_pull_all();
        let (t, e) = (h.total_power(), h.total_power_exact());
        assert!(
            rel(t[0], e[0]) < 1e-12 && rel(t[0], 10.0 + 0.01 * 1.0) < 1e-12,
            "{t:?} {e:?}"
        );
    }

    /// Cost of one push-pull of a 2^18-leaf polygon (run with `--ignored --nocapture`).
    #[test]
    #[ignore]
    fn push_pull_timing() {
        let scene = room();
        let mut h = Hierarchy::new(&scene, &settings(4.0 / 512.0, 10)).unwrap();
        assert_eq!(h.depth(1), 9);
        let t = std::time::Instant::now();
        for i in 0..20u32 {
            h.add_unpushed(1, NodeId::new(3, i % 8, i / 8 % 8), [1.0; 3]);
            h.push_pull(1);
        }
        println!(
            "push_pull of {} nodes: {:?} each",
            tree_size(9),
            t.elapsed() / 20
        );
    }

    #[test]
    fn settings_are_validated() {
        let scene = room();
        let ok = HierarchySettings::for_scene(&scene);
        assert!(Hierarchy::new(&scene, &ok).is_ok());
        let name = |s: HierarchySettings| match Hierarchy::new(&scene, &s) {
            Err(Error::Setting { setting, msg }) => (setting.name(), msg),
            other => panic!(
                "expected a setting error, got {:?}",
                other.map(|h| h.node_count())
            ),
        };
        assert_eq!(
            name(HierarchySettings {
                patch_size: 0.0,
                ..ok.clone()
            })
            .0,
            "patch_size"
        );
        assert_eq!(
            name(HierarchySettings {
                patch_size: f64::NAN,
                ..ok.clone()
            })
            .0,
            "patch_size"
        );
        assert_eq!(
            name(HierarchySettings {
                patch_size: f64::INFINITY,
                ..ok.clone()
            })
            .0,
            "patch_size"
        );
        let (n, msg) = name(HierarchySettings {
            max_level: 13,
            ..ok.clone()
        });
        assert_eq!(n, "max_level");
        assert!(msg.contains("12"), "{msg}");
        assert_eq!(
            name(HierarchySettings {
                shooter_size: -1.0,
                ..ok.clone()
            })
            .0,
            "shooter_size"
        );
        assert_eq!(
            name(HierarchySettings {
                shooter_size: f64::NAN,
                ..ok.clone()
            })
            .0,
            "shooter_size"
        );
        assert_eq!(
            name(HierarchySettings {
                min_power_fraction: 1.0,
                leave_out: true,
                ..ok.clone()
            })
            .0,
            "min_power_fraction"
        );
        assert_eq!(
            name(HierarchySettings {
                min_power_fraction: -0.1,
                leave_out: true,
                ..ok.clone()
            })
            .0,
            "min_power_fraction"
        );
        // Too many nodes is refused before allocating: 5 polygons at 12 levels is ~112 million.
        let big: Vec<Polygon> = (0..5)
            .map(|i| {
                Polygon::new(
                    &[
                        v(0.0, 0.0, i as f64),
                        v(1.0, 0.0, i as f64),
                        v(1.0, 1.0, i as f64),
                    ],
                    [0.5; 3],
                    [0.0; 3],
                    0,
                )
            })
            .collect();
        let big = Scene::from_polygons("big", big, vec!["o".into()]);
        let (n, msg) = match Hierarchy::new(
            &big,
            &HierarchySettings {
                patch_size: 1e-6,
                max_level: 12,
                ..ok.clone()
            },
        ) {
            Err(Error::Setting { setting, msg }) => (setting.name(), msg),
            other => panic!(
                "expected a setting error, got {:?}",
                other.map(|h| h.node_count())
            ),
        };
        assert_eq!(n, "patch_size");
        assert!(msg.contains("nodes"), "{msg}");
    }
}
