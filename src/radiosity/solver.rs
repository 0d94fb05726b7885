//! The progressive loop, one shot top to bottom as the paper's steps: choose the shooter
//! (greedy, with its polygon's delayed push-pull), render its hemicube, decode the links, add
//! `rho * dB_shooter * F(receiver -> shooter)` to each receiver's unpushed radiosity, and clear
//! the shooter's unshot radiosity. Generic over [`Hemicube`], so it never sees Vulkan.

use crate::error::{Error, Result, Setting};
use crate::radiosity::cull::Culling;
use crate::radiosity::decode::{DecodeStats, Decoder, Link, Variant};
use crate::radiosity::formfactor::AcosMode;
use crate::radiosity::hemicube::{pixel_count, Hemicube, Readback, RenderTiming, Shot};
use crate::radiosity::hierarchy::{Hierarchy, HierarchySettings, Shooter};
use crate::radiosity::node::NodeId;
use crate::radiosity::spread::{self, ShooterParts};
use crate::scene::{DrawUnit, Rgb, Scene};
use std::time::Instant;

/// Every setting of a solve.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolveSettings {
    pub hierarchy: HierarchySettings,
    pub variant: Variant,
    /// Hemicube resolution bounds; each shot's R is chosen between them from its power.
    pub max_res: u32,
    pub min_res: u32,
    pub lod_bias: f32,
    /// Near receivers finer: a hemicube pixel links a node no larger than this times its
    /// distance to the shooter's centre, finer than the mip selection where that is coarser
    /// (down to the polygon's deepest level); 0 keeps the paper's links. Close to a shooter
    /// the form factor varies across a coarse node far more than the value at its centre
    /// shows (a ceiling's row along a wall it meets, seen at grazing angles, where the
    /// pixels' footprint, and with it the mip level, is large).
    pub near_receiver: f32,
    pub acos: AcosMode,
    /// Stop after this many shots.
    pub shots: Option<usize>,
    /// Stop when unshot power falls to this fraction of the emitted power.
    pub until: Option<f64>,
    /// Stop when the estimated error of the answer ([`Solver::error_estimate`]) falls to this
    /// fraction of the total power in every channel. With no stop given at all:
    /// [`SolveSettings::DEFAULT_TOLERANCE`].
    pub tolerance: Option<f64>,
    /// Timing floor: render with a trivial ID-only fragment shader (results meaningless).
    pub floor_shader: bool,
    /// Shade only visible hemicube pixels: a depth-only pre-pass, then the analytic shader at
    /// depth EQUAL (the same pixels as one pass, bit for bit).
    pub depth_prepass: bool,
    /// How shots are accelerated ([`Acceleration`]).
    pub accel: Acceleration,
    /// Energy closure: scale each shot's form factors so that its receivers get the larger of
    /// what the links deliver and what the pixels saw covered, at most all it sent; the rest
    /// leaves the scene (see [`Solver::step`]). Off reproduces the paper's method exactly,
    /// losing what no pixel centre links.
    pub closure: bool,
    /// Shoot from where the node's unshot power lies ([`Hierarchy::power_centroid`]) rather
    /// than from its centre: a node partly hidden (under a block, around a lamp hanging just
    /// below it) then sees the scene from its lit part instead of from inside the pocket,
    /// where its energy would be lost. With it, the node's links take its unshot radiosity
    /// where it lies ([`spread`]: near receivers by its parts, far ones by the first-order
    /// term). Off (`--centre-shots`) reproduces the paper's method.
    pub power_centroid: bool,
    /// Links received finer where their analytic factor varies across the node, at most this
    /// many levels below where the mip selection put them ([`Decoder::set_refine`]); 0 keeps
    /// the paper's links.
    pub refine_links: u8,
    /// As `refine_links`, for the strong shots only: those at the largest resolution and
    /// those with at least [`SolveSettings::REFINE_STRONG_FROM`] of the first shot's power (the
    /// direct light and the first bounces), at least this many levels. A strong shot's links
    /// carry the most energy each, and its coarse links leave the largest steps (the Cornell
    /// blocks' faces lit at a grazing angle); the weak tail keeps the mip selection's links. 0
    /// keeps the paper's links.
    pub refine_strong: u8,
    /// Cut polygons shot in runs of pieces: where the greedy choice picks a piece of a
    /// polygon the loader cut ([`Scene::split_elongated`]) at its root, the piece shoots
    /// together with its neighbours along the cut, from the strip of the polygon as loaded
    /// that they tile: the whole polygon where its longest edge is under twice the shooter
    /// size (the side of the largest square root that is shot whole), else the fewest equal
    /// runs that are. One shot instead of one per piece. Off shoots each piece by itself.
    pub whole_cuts: bool,
    /// Shots drawn together, at most: up to this many greedy shooters of one state, on
    /// different polygons and at one resolution, drawn into the tiles of one attachment in one
    /// submission ([`Hemicube::render_batch`]), then taken one after another. 1 draws each shot
    /// from the state the one before it left (the paper's method).
    pub batch: usize,
    /// Draw ahead (on by default): once a batch of weak shots is drawn (each with less than
    /// [`SolveSettings::REFINE_STRONG_FROM`] of the first shot's power), the next batch (of one
    /// shot or more) is chosen and submitted before it is taken, so the hemicube draws it
    /// while the CPU decodes and delivers, from a state without the taken batch's shots (its
    /// polygons passed over). A batch with a stronger shot is taken before the next is
    /// chosen: it changes the state too much for a choice made without it. Off: each batch is
    /// drawn when the one before it is taken (the paper's order). Needs a backend that draws
    /// ahead ([`Hemicube::draws_ahead`]); ignored otherwise.
    pub draw_ahead: bool,
}

/// A run of a cut polygon's pieces shot together ([`SolveSettings::whole_cuts`]): the run
/// (an index into the solver's runs) and its pieces' unshot power and area together.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WholeCut {
    pub run: usize,
    pub power: Rgb,
    pub area: f64,
}

/// A shot chosen ([`Solver::select`]) and not yet taken ([`Solver::take`]).
struct Pending {
    start: Instant,
    /// Seconds the choice took, its push-pull (`push_pull_s` of them) included.
    select_s: f64,
    push_pull_s: f64,
    shooter: Shooter,
    whole: Option<WholeCut>,
    shot: Shot,
    /// The shooting node's centre (the shot's centre may be its power's centroid).
    node_centre: glam::DVec3,
    /// Where its batch drew it; `None`: it is drawn alone when taken.
    drawn: Option<Drawn>,
    /// Its links are refined at [`SolveSettings::refine_strong`] levels
    /// ([`SolveSettings::REFINE_STRONG_FROM`]): `heavy`, or at the largest resolution.
    strong: bool,
    /// It carries at least [`SolveSettings::REFINE_STRONG_FROM`] of the first shot's power:
    /// nothing is drawn ahead of it ([`SolveSettings::draw_ahead`]).
    heavy: bool,
}

/// A shot chosen and not taken when a solve stopped (the batch chosen ahead of the last one
/// taken, [`SolveSettings::draw_ahead`]): what a saved solve keeps of it
/// ([`Solver::export_state`]), so that a resumed solve takes it first, as the solve that never
/// stopped did, instead of choosing from the state after the last shot.
#[derive(Clone, Debug, PartialEq)]
pub struct ChosenShot {
    pub shooter: Shooter,
    /// Its run of pieces shot together, with their power and area when chosen.
    pub whole: Option<WholeCut>,
    pub shot: Shot,
    /// The shooting node's centre (the shot's may be its power's centroid).
    pub node_centre: glam::DVec3,
    pub strong: bool,
    pub heavy: bool,
}

impl Pending {
    fn chosen(&self) -> ChosenShot {
        ChosenShot {
            shooter: self.shooter,
            whole: self.whole,
            shot: self.shot.clone(),
            node_centre: self.node_centre,
            strong: self.strong,
            heavy: self.heavy,
        }
    }

    /// A restored [`ChosenShot`], still to be drawn (its seconds start now).
    fn restored(c: ChosenShot) -> Pending {
        Pending {
            start: Instant::now(),
            select_s: 0.0,
            push_pull_s: 0.0,
            shooter: c.shooter,
            whole: c.whole,
            shot: c.shot,
            node_centre: c.node_centre,
            drawn: None,
            strong: c.strong,
            heavy: c.heavy,
        }
    }
}

/// A shot drawn in a batch: its pixels' place in the solver's `batch_pixels` (the `index`-th
/// shot's), its culling, and its shares of the batch's seconds.
struct Drawn {
    index: usize,
    culling: Option<Culling>,
    cull_s: f64,
    render_s: f64,
    timing: RenderTiming,
}

/// A run of adjacent polygons that may shoot together: a cut polygon's pieces `pieces`
/// tiling the strip `corners` of the polygon as loaded (normal `normal`), or one polygon
/// by itself.
#[derive(Clone, Debug)]
struct PieceRun {
    pieces: std::ops::Range<usize>,
    corners: [glam::DVec3; 4],
    normal: glam::DVec3,
}

/// The runs of [`SolveSettings::whole_cuts`], covering every polygon once in order: each cut
/// polygon ([`DrawUnit`]) narrower than `limit` across its cut in the fewest equal runs of
/// pieces whose strip is shorter than `limit` along it, every other polygon by itself.
fn piece_runs(units: &[DrawUnit], limit: f64) -> Vec<PieceRun> {
    let mut runs = Vec::with_capacity(units.len());
    for u in units {
        let c = u.outline.corners;
        let edge = |a: usize, b: usize| (c[b] - c[a]).length();
        // Piece i tiles the strip [i, i + 1] / count of the outline's parameter square along
        // the cut: along u the edges 0-1 and 3-2 run along it, 1-2 and 0-3 across.
        let (along, across) = if u.along_u {
            (edge(0, 1).max(edge(3, 2)), edge(1, 2).max(edge(0, 3)))
        } else {
            (edge(1, 2).max(edge(0, 3)), edge(0, 1).max(edge(3, 2)))
        };
        // At most `k` pieces (each `along / count` long) make a strip shorter than `limit`;
        // `n` runs of `count / n` pieces, rounded, hold at most `k` each.
        let n = if u.count < 2 || across >= limit {
            u.count
        } else {
            let k = ((limit * u.count as f64 / along).ceil() as usize).saturating_sub(1);
            u.count.div_ceil(k.max(1))
        };
        if n == u.count {
            runs.extend((u.first..u.first + u.count).map(|q| PieceRun {
                pieces: q..q + 1,
                corners: c,
                normal: u.outline.normal,
            }));
            continue;
        }
        let bound = |i: usize| (i * u.count + n / 2) / n;
        for i in 0..n {
            let (a, b) = (bound(i), bound(i + 1));
            let (t0, t1) = (a as f64 / u.count as f64, b as f64 / u.count as f64);
            let uv = if u.along_u {
                [(t0, 0.0), (t1, 0.0), (t1, 1.0), (t0, 1.0)]
            } else {
                [(0.0, t0), (1.0, t0), (1.0, t1), (0.0, t1)]
            };
            runs.push(PieceRun {
                pieces: u.first + a..u.first + b,
                corners: uv.map(|(s, t)| crate::scene::bilinear(&c, s, t)),
                normal: u.outline.normal,
            });
        }
    }
    runs
}

/// How a shot's power is accelerated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Acceleration {
    /// Per channel: the first shot plain (it measures the return fraction), then
    /// over-relaxation where the measured return fraction says the scene is stiff (at least
    /// [`Solver::STIFF`]) and overshooting elsewhere.
    Auto,
    /// Each shooter sends exactly its unshot radiosity (the paper's method).
    Plain,
    /// Overshooting (Feda and Purgathofer 1992): each shooter also shoots its share of the
    /// ambient unshot radiosity ahead of time, leaving itself a negative residual.
    Overshoot,
    /// Over-relaxation (Gortler, Cohen and Slusallek 1994: progressive refinement is Southwell
    /// iteration): a shooter with positive unshot radiosity sends `omega dB`, `omega` the SOR
    /// optimum `2 / (1 + sqrt(1 - mu^2))` for the spectral radius `mu` estimated as the mean
    /// fraction of a shot's power that comes back as unshot power, leaving `(1 - omega) dB`.
    Relax,
}

impl Acceleration {
    pub fn name(self) -> &'static str {
        match self {
            Acceleration::Auto => "auto",
            Acceleration::Plain => "plain",
            Acceleration::Overshoot => "overshoot",
            Acceleration::Relax => "relax",
        }
    }
}

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The estimated error reached the tolerance.
    Converged,
    /// Unshot power reached `until`.
    Until,
    /// The requested number of shots was taken.
    Shots,
    /// The safety cap on shots ([`SolveSettings::DEFAULT_SHOT_CAP`]) was reached first: the
    /// answer is not converged.
    ShotCap,
    /// No unshot power was left.
    NothingToShoot,
}

impl SolveSettings {
    /// Defaults for a scene: hybrid-clamp, R in [64, 256], LOD bias 0.5, exact angles, and
    /// with neither stop given, unshot below 1 % of emitted or 2,000 shots.
    ///
    /// Why 0.5: nearest-mip selection rounds the LOD, so at bias 0 the chosen texels are
    /// 0.7 to 1.4 pixels wide and the smaller ones can fall between pixel centres: such nodes
    /// are never seen and receive nothing (measured: -1.4 % on the C-14 receiver, -4 % in a
    /// closed box at R = 256; negative biases lose more). Bias 0.5 turns the rounding into a
    /// floor, texels of 1 to 2 pixels, and no node is missed (-0.08 % and -0.5 %).
    pub fn for_scene(scene: &Scene) -> SolveSettings {
        SolveSettings {
            hierarchy: HierarchySettings::for_scene(scene),
            variant: Variant::HybridClamp,
            max_res: Self::DEFAULT_MAX_RES,
            min_res: Self::DEFAULT_MIN_RES,
            lod_bias: Self::DEFAULT_LOD_BIAS,
            near_receiver: Self::DEFAULT_NEAR_RECEIVER,
            acos: AcosMode::Exact,
            shots: None,
            until: None,
            tolerance: None,
            floor_shader: false,
            depth_prepass: true,
            accel: Acceleration::Auto,
            closure: true,
            power_centroid: true,
            refine_links: 0,
            refine_strong: Self::DEFAULT_REFINE_STRONG,
            whole_cuts: true,
            batch: Self::DEFAULT_BATCH,
            draw_ahead: true,
        }
    }

    /// Default [`SolveSettings::batch`].
    pub const DEFAULT_BATCH: usize = 1;
    /// Largest [`SolveSettings::batch`].
    pub const MAX_BATCH: usize = 1024;

    /// The shots [`SolveSettings::refine_strong`] refines: those at the largest resolution
    /// (every shot at a fixed one, so that a solve stays linear in the emission) and those
    /// whose power (as the resolution rule counts it, [`Solver::resolution`]) is at least this
    /// fraction of the first shot's. Cornell box, default stop, against the path-traced
    /// reference: the short block's front, whose row-to-row jumps were 4.0 points with only the
    /// shots at the largest resolution refined (power about the first's), 1.2 points at 1/64
    /// (1.6 at 1/32), lit RMS 1.68 -> 1.65 %, 1.1x the time (docs/results.md, "The blocks'
    /// bands, refined").
    pub const REFINE_STRONG_FROM: f64 = 1.0 / 64.0;
    /// Default [`SolveSettings::refine_strong`]: two levels. Cornell box, default stop, against
    /// the path-traced reference: lit RMS 1.82 % -> 1.71 %, the tall block's column sawtooth
    /// (the standard deviation of neighbouring columns' differences) 3.0 -> 1.05 points, in the
    /// same time; three levels refine the same links (docs/results.md).
    pub const DEFAULT_REFINE_STRONG: u8 = 2;
    /// Default largest hemicube resolution.
    pub const DEFAULT_MAX_RES: u32 = 256;
    /// Default smallest hemicube resolution.
    pub const DEFAULT_MIN_RES: u32 = 64;
    /// Default mip LOD bias (see [`SolveSettings::for_scene`]).
    pub const DEFAULT_LOD_BIAS: f32 = 0.5;
    /// Default near-receiver fraction ([`SolveSettings::near_receiver`]): a node at most a
    /// quarter of its distance to the shooter. Measured on the Cornell box against the
    /// path-traced reference, converged: lit RMS 2.08 % without, 1.79 % at 0.25, 1.76 % at
    /// 0.125, 2.06 % at 1, in the same time.
    pub const DEFAULT_NEAR_RECEIVER: f32 = 0.25;
    /// With no stop given: stop when the estimated error is this fraction of the total power.
    /// The estimate bounds what the solve still has to move, not where: what is left unshot
    /// sits in the nodes not yet shot, and their near receivers (a block's foot on the floor)
    /// miss most of it, which the ambient term spreads evenly. On the Cornell box the lit RMS
    /// error against a path tracer was 4.5 % at 1 %, 3.2 % at 0.5 %, 2.2 % at 0.4 % and 0.3 %
    /// with the estimate's first, per-polygon magnitudes, so the default is 0.4 %; with the
    /// leaves' magnitudes it is 2.18 % at 0.4 % against the 262,144-path reference (2.43 %
    /// before), at 1,595 shots instead of 1,137 (docs/results.md).
    pub const DEFAULT_TOLERANCE: f64 = 0.004;
    /// Without `shots`: stop after this many shots all the same, with a warning.
    pub const DEFAULT_SHOT_CAP: usize = 100_000;

    /// Checks ranges and contradictions; errors name the setting ([`Setting`]).
    pub fn validate(&self) -> Result<()> {
        self.hierarchy.validate()?;
        let even = |r: u32| r >= 8 && r.is_multiple_of(2) && r <= 8192;
        if !even(self.max_res) {
            return Err(Error::setting(
                Setting::MaxRes,
                format!("{} must be even and in [8, 8192]", self.max_res),
            ));
        }
        if !even(self.min_res) || self.min_res > self.max_res {
            return Err(Error::setting(
                Setting::MinRes,
                format!(
                    "{} must be even, at least 8 and at most the largest resolution {}",
                    self.min_res, self.max_res
                ),
            ));
        }
        if !self.lod_bias.is_finite() || self.lod_bias.abs() > 16.0 {
            return Err(Error::setting(
                Setting::LodBias,
                format!("{} must be finite and within +-16", self.lod_bias),
            ));
        }
        if !(self.near_receiver.is_finite() && (0.0..=16.0).contains(&self.near_receiver)) {
            return Err(Error::setting(
                Setting::NearReceiver,
                format!("{} must be in [0, 16] (0: off)", self.near_receiver),
            ));
        }
        if let Some(u) = self.until {
            if !(u.is_finite() && (0.0..1.0).contains(&u)) {
                return Err(Error::setting(
                    Setting::Until,
                    format!("{u} must be in [0, 1)"),
                ));
            }
        }
        if let Some(t) = self.tolerance {
            if !(t.is_finite() && t > 0.0 && t < 1.0) {
                return Err(Error::setting(
                    Setting::Tolerance,
                    format!("{t} must be in (0, 1)"),
                ));
            }
        }
        for (levels, setting) in [
            (self.refine_links, Setting::RefineLinks),
            (self.refine_strong, Setting::RefineStrong),
        ] {
            if levels > crate::radiosity::node::MAX_LEVEL {
                return Err(Error::setting(
                    setting,
                    format!(
                        "{levels} must be at most the deepest level, {}",
                        crate::radiosity::node::MAX_LEVEL
                    ),
                ));
            }
        }
        if !(1..=Self::MAX_BATCH).contains(&self.batch) {
            return Err(Error::setting(
                Setting::Batch,
                format!("{} must be in [1, {}]", self.batch, Self::MAX_BATCH),
            ));
        }
        if self.shots == Some(0) {
            return Err(Error::setting(Setting::Shots, "must be at least 1"));
        }
        Ok(())
    }

    fn shot_limit(&self) -> usize {
        self.shots.unwrap_or(Self::DEFAULT_SHOT_CAP)
    }

    /// The error tolerance in force: the one given, else the default when no stop is given.
    fn tolerance(&self) -> Option<f64> {
        match (self.shots, self.until, self.tolerance) {
            (_, _, Some(t)) => Some(t),
            (None, None, None) => Some(Self::DEFAULT_TOLERANCE),
            _ => None,
        }
    }
}

/// Accumulated seconds per stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageTimes {
    pub total: f64,
    /// GPU: the hemicube render pass (timestamps).
    pub raster: f64,
    /// GPU: the copy into the staging buffer (timestamps).
    pub readback: f64,
    /// CPU: submit to fence, including both GPU stages and the driver's overhead.
    pub wait: f64,
    pub decode: f64,
    pub update: f64,
    pub push_pull: f64,
    /// Choosing the shooter, without its push-pull.
    pub select: f64,
}

/// What the shots left out (see [`crate::radiosity::cull`]), summed over shots.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LeftOutCounts {
    /// Polygon draws culled (behind the shooter's plane).
    pub polygons_culled: u64,
    /// Vertices not drawn because of it (per face drawn).
    pub vertices_culled: u64,
    /// Hemicube faces that saw no geometry and were not drawn.
    pub faces_skipped: u64,
    /// Shots proven to see no occluder, whose partial-occlusion pass was skipped.
    pub occlusion_passes_skipped: u64,
    /// Links to receivers of reflectance 0, whose update was skipped.
    pub updates_skipped: u64,
    /// CPU seconds spent deciding all this.
    pub cull_s: f64,
}

/// One shot's record.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShotRecord {
    pub index: usize,
    pub polygon: usize,
    pub level: u8,
    /// Polygons the shot came from: 1, or the pieces of a cut polygon shot together
    /// ([`SolveSettings::whole_cuts`]), of which `polygon` is the one the choice picked.
    pub pieces: u32,
    pub res: u32,
    pub links: usize,
    /// Power the shooter sent, per channel.
    pub power: Rgb,
    /// Unshot power after the shot over emitted power (channels summed).
    pub unshot_fraction: f64,
    /// Cumulative solve time after the shot, seconds.
    pub time_s: f64,
    pub decode: DecodeStats,
    /// The shot's energy balance per channel: power sent (`A_shooter` times what it shot),
    /// power its receivers got (incident, before their reflectance), and power that left the
    /// scene (with closure `sent - received`, at most the share of the pixels that saw
    /// nothing; without, that share). With closure `sent = received + escaped` to round-off.
    pub sent: Rgb,
    pub received: Rgb,
    pub escaped: Rgb,
    /// The scale closure applied to the shot's form factors (1 without closure).
    pub closure_scale: f64,
}

/// Where one shot's time went, for a timeline ([`Solver::enable_trace`]): seconds from the
/// solver's creation to the shot's start, then each stage's duration in the order they run.
/// `render_s` is the CPU's wait for the hemicube (record, submit, fence, map); `raster_s` and
/// `readback_s` are the GPU's timestamps inside it.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ShotTrace {
    pub start_s: f64,
    /// The shooter choice, its delayed push-pull included (`push_pull_s` of it).
    pub select_s: f64,
    pub push_pull_s: f64,
    pub cull_s: f64,
    pub render_s: f64,
    pub raster_s: f64,
    pub readback_s: f64,
    pub decode_s: f64,
    pub update_s: f64,
}

/// The progressive solver.
pub struct Solver<'s, H: Hemicube> {
    pub scene: &'s Scene,
    pub hierarchy: Hierarchy,
    pub settings: SolveSettings,
    hemicube: H,
    decoder: Decoder,
    links: Vec<Link>,
    /// The node area of each of `links` (reused between shots).
    link_areas: Vec<f64>,
    /// Per link, what its delivery is multiplied by per channel ([`spread`]), and its
    /// `area * form factor` for the normalisation (reused between shots).
    link_weights: Vec<Rgb>,
    link_af: Vec<f64>,
    reference_power: Option<f64>,
    /// The unshot magnitudes per leaf after the last shot, when taken ([`Solver::error_estimate`]).
    leaf_magnitude: Option<Rgb>,
    /// [`Solver::split_factor`] of the scene and settings (the scene's diagonal is O(polygons)).
    split_factor: f64,
    emitted: f64,
    /// Area-weighted mean reflectance and total area, for the ambient estimate.
    mean_reflectance: Rgb,
    total_area: f64,
    /// Per channel, power sent and power returned (sum of `|power| * r` over shots, `r` the
    /// fraction of a shot that comes back as unshot power: `sum_links rho A_n F / A_shooter`),
    /// for the relaxation's spectral-radius estimate and the error estimate.
    sent_returned: [Rgb; 2],
    /// Why the solve stopped, once it has.
    stopped: Option<StopReason>,
    /// [`Solver::recentred_shots`].
    recentred: u64,
    /// Per-shot timelines, when enabled ([`Solver::enable_trace`]), and the clock they start on.
    trace: Option<Vec<ShotTrace>>,
    epoch: Instant,
    pub times: StageTimes,
    pub history: Vec<ShotRecord>,
    pub left_out: LeftOutCounts,
    /// Distance below which a point counts as on a plane (as the hemicube's clip offset).
    plane_eps: f64,
    /// Per polygon, the draw unit that draws it ([`Scene::draw_units`]: a polygon the loader
    /// cut is drawn whole), and per unit its vertices (3 per triangle drawn).
    unit_of: Vec<u32>,
    unit_vertices: Vec<u64>,
    /// The runs of pieces that may shoot together ([`SolveSettings::whole_cuts`]), and per
    /// polygon its run.
    runs: Vec<PieceRun>,
    run_of: Vec<u32>,
    /// Vertices of all units as the hemicube draws them.
    vertices_total: u64,
    /// The shots of the last batch not yet taken, in order, and their pixels one after
    /// another ([`Solver::draw_batch`]).
    pending: std::collections::VecDeque<Pending>,
    batch_pixels: Vec<[f32; 4]>,
    /// The batch in flight ([`SolveSettings::draw_ahead`]).
    ahead: Vec<Pending>,
    /// The batch chosen ahead and not drawn or not taken when the solve stopped (or restored
    /// from a saved solve's [`ChosenShot`]s): the first drawn when the solve goes on.
    parked: Vec<Pending>,
    /// Per polygon, whether a shooter of the batch being chosen holds it (reused).
    excluded: Vec<bool>,
}

impl<'s, H: Hemicube> Solver<'s, H> {
    pub fn new(
        scene: &'s Scene,
        hierarchy: Hierarchy,
        hemicube: H,
        settings: SolveSettings,
    ) -> Result<Self> {
        settings.validate()?;
        if settings.max_res > hemicube.max_res() {
            return Err(Error::setting(
                Setting::MaxRes,
                format!(
                    "{} exceeds the backend's {}",
                    settings.max_res,
                    hemicube.max_res()
                ),
            ));
        }
        let emitted: f64 = hierarchy.emitted_power().iter().sum();
        let total_area: f64 = scene.polygons.iter().map(|p| p.area).sum();
        let mut mean_reflectance = [0.0; 3];
        for p in &scene.polygons {
            for (m, r) in mean_reflectance.iter_mut().zip(p.reflectance) {
                *m += p.area * r / total_area;
            }
        }
        let units = scene.draw_units();
        let unit_of = scene.unit_of_polygons(&units);
        let unit_vertices: Vec<u64> = units
            .iter()
            .map(|u| 3 * u.outline.triangle_count() as u64)
            .collect();
        let runs = piece_runs(&units, 2.0 * settings.hierarchy.shooter_size);
        let mut run_of = vec![0u32; scene.polygons.len()];
        for (i, r) in runs.iter().enumerate() {
            run_of[r.pieces.clone()].fill(i as u32);
        }
        let mut hierarchy = hierarchy;
        hierarchy.set_shooter_groups(settings.whole_cuts.then(|| run_of.clone()))?;
        let split_factor = Self::split_factor(scene, &settings);
        let mut decoder = Decoder::new(&hierarchy)?;
        decoder.set_acos(settings.acos);
        decoder.set_gaps(settings.closure);
        decoder.set_refine(settings.refine_links);
        Ok(Solver {
            mean_reflectance,
            total_area,
            sent_returned: [[0.0; 3]; 2],
            stopped: None,
            recentred: 0,
            trace: None,
            epoch: Instant::now(),
            scene,
            decoder,
            hierarchy,
            settings,
            hemicube,
            links: Vec::new(),
            link_areas: Vec::new(),
            link_weights: Vec::new(),
            link_af: Vec::new(),
            reference_power: None,
            leaf_magnitude: None,
            emitted,
            times: StageTimes::default(),
            history: Vec::new(),
            left_out: LeftOutCounts::default(),
            plane_eps: 1e-7 * scene.diagonal(),
            split_factor,
            vertices_total: unit_vertices.iter().sum(),
            unit_of,
            unit_vertices,
            runs,
            run_of,
            pending: std::collections::VecDeque::new(),
            batch_pixels: Vec::new(),
            ahead: Vec::new(),
            parked: Vec::new(),
            excluded: Vec::new(),
        })
    }

    /// Unshot power over emitted power, channels summed: the magnitudes per polygon (the same
    /// as the plain sum without overshooting, where unshot power is never negative), or those
    /// per leaf where they were taken after the last shot (near a stop and after
    /// [`Solver::finish`]), which also count an overshoot's debts beside fresh power on one
    /// polygon. This is what `until` stops on.
    pub fn unshot_fraction(&self) -> f64 {
        if self.emitted > 0.0 {
            let polygons = self.hierarchy.unshot_power_abs();
            let leaves = self.leaf_magnitude.map_or(0.0, |m| m.iter().sum::<f64>());
            polygons.max(leaves) / self.emitted
        } else {
            0.0
        }
    }

    /// Takes the stops' unshot magnitudes per leaf once those per polygon (cheaper, never
    /// larger) meet the tolerance or `until`, and forgets them otherwise: both stops then count
    /// an overshoot's debts beside the fresh power that a polygon's sum cancels.
    fn measure_stop(&mut self) {
        self.leaf_magnitude = None;
        let tolerance_met = self
            .settings
            .tolerance()
            .is_some_and(|tol| self.error_estimate().iter().all(|&e| e <= tol));
        let until_met = self
            .settings
            .until
            .is_some_and(|u| self.unshot_fraction() <= u);
        if tolerance_met || until_met {
            self.leaf_magnitude = Some(self.hierarchy.leaf_unshot_magnitude());
        }
    }

    /// True when a stop condition holds.
    pub fn done(&self) -> bool {
        self.stop_reason().is_some()
    }

    /// The stop condition that holds, if any (the first of: nothing left to shoot, the error
    /// tolerance, `until`, the requested shots, the safety cap).
    pub fn stop_reason(&self) -> Option<StopReason> {
        if self.stopped.is_some() {
            return self.stopped;
        }
        if let Some(t) = self.settings.tolerance() {
            if self.error_estimate().iter().all(|&e| e <= t) {
                return Some(StopReason::Converged);
            }
        }
        if let Some(u) = self.settings.until {
            if self.leaf_magnitude.is_some() && self.unshot_fraction() <= u {
                return Some(StopReason::Until);
            }
        }
        if self.history.len() >= self.settings.shot_limit() {
            return Some(if self.settings.shots.is_some() {
                StopReason::Shots
            } else {
                StopReason::ShotCap
            });
        }
        None
    }

    /// The measured return fraction `mu` per channel: the power-weighted mean fraction of a
    /// shot's power that came back as unshot power (`rho` in a closed box of uniform `rho`,
    /// less in an open scene); 0 before the first shot.
    pub fn return_fraction(&self) -> Rgb {
        let [sent, returned] = self.sent_returned;
        std::array::from_fn(|k| {
            if sent[k] > 0.0 {
                (returned[k] / sent[k]).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
    }

    /// The estimated error of the answer per channel, relative to the total power: the unshot
    /// power amplified by what its interreflection will still add, `|U| / (1 - mu)` with `mu`
    /// the measured return fraction (at most 0.9999), over the power `sum A B` so far. It
    /// bounds what the solve still has to move, not the discretisation's error. A channel with
    /// no power counts 0.
    ///
    /// `|U|` is the magnitudes per leaf ([`Hierarchy::leaf_unshot_magnitude`]) where they were
    /// taken after the last shot, which [`Solver::step`] does once the cheaper magnitudes per
    /// polygon (never larger) meet the tolerance, and [`Solver::finish`] always: with
    /// overshooting a polygon holds its shooters' debts and fresh unshot power side by side,
    /// and their sum, per polygon, hid 4-5x the unshot power at the Cornell box's stop.
    pub fn error_estimate(&self) -> Rgb {
        let polygons = self.hierarchy.unshot_power_abs_rgb();
        let unshot: Rgb = match self.leaf_magnitude {
            Some(leaves) => std::array::from_fn(|k| leaves[k].max(polygons[k])),
            None => polygons,
        };
        let total = self.hierarchy.total_power();
        let mu = self.return_fraction();
        std::array::from_fn(|k| {
            if unshot[k] == 0.0 {
                0.0
            } else if total[k] > 0.0 {
                unshot[k] / (1.0 - mu[k].min(0.9999)) / total[k]
            } else {
                f64::INFINITY
            }
        })
    }

    /// The over-relaxation factor per channel: `1 + SAFETY (omega_opt - 1)`, `omega_opt =
    /// 2 / (1 + sqrt(1 - mu^2))` the SOR optimum for the spectral radius `mu`, estimated as
    /// the power-weighted mean fraction of the shots so far that came back as unshot power
    /// (`rho * s`: 0.999 in a closed box of rho 0.999, less in an open scene). Before the
    /// first shot there is no estimate, and below a return fraction of 0.85 the scene is not
    /// stiff: 1 in both cases. Above the optimum greedy over-relaxation slows
    /// down sharply (a model of the stiff box at rho 0.999: 1,005 shots at the optimum,
    /// 200,000+ at 1.02 times it), hence the margin; at most 1.95.
    pub fn relaxation(&self) -> Rgb {
        const SAFETY: f64 = 0.9;
        let mu = self.return_fraction();
        std::array::from_fn(|k| {
            let mu = mu[k];
            if mu < Self::STIFF {
                return 1.0;
            }
            let opt = 2.0 / (1.0 + (1.0 - mu * mu).sqrt());
            (1.0 + SAFETY * (opt - 1.0)).min(1.95)
        })
    }

    /// Below this return fraction a scene is not stiff: plain shooting converges in a few
    /// hundred shots, and greedy over-relaxation was measured to cost shots there (an open
    /// 20 m corridor lit by a strip: 672 against 458 at omega 1.11).
    pub const STIFF: f64 = 0.85;

    /// The hemicube resolution for a shooter of `power`: `R^2` grows with power so that every
    /// link carries about the same energy, `R = max_res` for the first (strongest) shooter,
    /// times `sqrt(min(1, (1 - mu) / (1 - MU_OPEN)))` with `mu` the measured return fraction
    /// (channels summed). A pixel's error matters in proportion to the share of the answer
    /// its shot carries, and in a scene that returns `mu` of every shot the direct part is
    /// about `1 - mu` of the answer: a closed box at rho 0.99 builds its answer from
    /// thousands of shots each of which carries 1/100 of what a light's shot in an open room
    /// does. Scenes that return at most `MU_OPEN` keep the plain power rule. The floor
    /// `min_res` is scaled by the same factor (not below [`Solver::STIFF_FLOOR`]): the
    /// weakest shots of a stiff scene carry a still smaller share of its answer than the
    /// weakest shots of an open one.
    fn resolution(&mut self, power: f64) -> u32 {
        let reference = *self.reference_power.get_or_insert(power);
        let [sent, returned] = self.sent_returned;
        let (sent, returned): (f64, f64) = (sent.iter().sum(), returned.iter().sum());
        let mu = if sent > 0.0 {
            (returned / sent).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let share = ((1.0 - mu) / (1.0 - Self::MU_OPEN)).min(1.0);
        let (min_res, max_res) = (self.settings.min_res, self.settings.max_res);
        // The floor falls by the same factor, to no less than STIFF_FLOOR (or the floor
        // given, if that is lower).
        let floor =
            (f64::from(min_res) * share.sqrt()).max(f64::from(Self::STIFF_FLOOR.min(min_res)));
        let r = f64::from(max_res) * (power / reference * share).sqrt() * self.split_factor;
        let r = r.clamp(floor, f64::from(max_res));
        let even = |r: f64| (r / 2.0).round() as u32 * 2;
        even(r).clamp(even(floor), max_res)
    }

    /// How many times finer than the default the shooters are split (`diagonal / 16` over
    /// `--shooter-size`, at least 1; 1 for a shooter size of 0): [`Solver::resolution`]
    /// scales its `R` by it, so splitting the same power into smaller shots keeps the
    /// resolution the power rule gives a shooter of the default size there, instead of
    /// coarsening every shot but the first (whose power, a light's strongest node, does not
    /// follow the shooter size). Coarser shooters keep the plain rule: their shots carry more
    /// power, which raises their resolution already.
    fn split_factor(scene: &Scene, settings: &SolveSettings) -> f64 {
        let size = settings.hierarchy.shooter_size;
        if size > 0.0 {
            (scene.diagonal() / HierarchySettings::SHOOTERS_PER_DIAGONAL / size).max(1.0)
        } else {
            1.0
        }
    }

    /// The lowest resolution a stiff scene's floor falls to.
    pub const STIFF_FLOOR: u32 = 32;

    /// The return fraction up to which `Solver::resolution` is the plain power rule: a
    /// room that sends back half of what it is shot.
    pub const MU_OPEN: f64 = 0.5;

    /// A batch takes a shooter only with at least this fraction of its first shooter's
    /// power ([`SolveSettings::batch`]): shots of one batch are chosen from the same state, so
    /// none should be much weaker than the greedy choice would take next.
    pub const BATCH_POWER: f64 = 0.5;

    /// Below this share of the hemisphere seeing a receiver, a shot from a node's power
    /// centroid is taken again from the node's centre ([`Solver::recentred_shots`]).
    pub const SEES_NOTHING: f64 = 0.01;

    /// Shots taken again from their node's centre because from its power's centroid they saw
    /// almost nothing ([`Solver::SEES_NOTHING`]).
    pub fn recentred_shots(&self) -> u64 {
        self.recentred
    }

    /// One shot; `None` when no unshot power is left.
    pub fn step(&mut self) -> Result<Option<&ShotRecord>> {
        if self.pending.is_empty() && !self.draw_batch()? {
            return Ok(None);
        }
        let Some(p) = self.pending.pop_front() else {
            return Ok(None);
        };
        self.take(p)?;
        if self.done() {
            // The batch drawn ahead waits for a solve that goes on ([`Solver::park_chosen`]).
            self.park_chosen()?;
        }
        Ok(self.history.last())
    }

    /// Chooses the next shot: the greedy shooter, passing over the polygons `excluded`
    /// marks, the last shot's polygon first while it holds a strong node
    /// ([`Hierarchy::choose_shooter_after`]), its run of pieces, resolution and centre.
    /// `None`: nothing (else) to shoot.
    fn select(&mut self, excluded: &[bool]) -> Option<Pending> {
        let start = Instant::now();
        let pp_before = self.hierarchy.push_pull_seconds();
        let last = self.history.last().map(|h| h.polygon);
        let mut shooter = self.hierarchy.choose_shooter_after(excluded, last)?;
        let (whole, run_pp) = self.whole_cut(&shooter);
        if let Some(w) = &whole {
            shooter.unshot = std::array::from_fn(|k| w.power[k] / w.area);
            shooter.power = w.power;
            shooter.area = w.area;
        }
        let power =
            shooter.power.iter().sum::<f64>().abs() * 4f64.powi(i32::from(shooter.near_levels));
        let res = self.resolution(power);
        let heavy = self
            .reference_power
            .is_some_and(|r| power >= SolveSettings::REFINE_STRONG_FROM * r);
        let strong = res == self.settings.max_res || heavy;
        let poly = &self.scene.polygons[shooter.polygon];
        let mut shot = Shot::of_node(shooter.polygon, poly, shooter.node, shooter.area, res);
        if let Some(w) = &whole {
            let c = self.runs[w.run].corners;
            shot.corners = c;
            shot.centre = 0.25 * c.iter().sum::<glam::DVec3>();
            shot.tangent = c[1] - c[0];
        }
        let node_centre = shot.centre;
        if self.settings.power_centroid {
            let centroid = match &whole {
                Some(w) => self.pieces_power_centroid(w),
                None => self
                    .hierarchy
                    .power_centroid(shooter.polygon, shooter.node)
                    .map(|(u, v)| poly.point(u, v)),
            };
            if let Some(c) = centroid {
                shot.centre = c;
            }
        }
        let select_s = start.elapsed().as_secs_f64();
        let pp = self.hierarchy.push_pull_seconds() - pp_before + run_pp;
        self.times.push_pull += pp;
        self.times.select += select_s - pp;
        Some(Pending {
            start,
            select_s,
            push_pull_s: pp,
            shooter,
            whole,
            shot,
            node_centre,
            drawn: None,
            strong,
            heavy,
        })
    }

    /// What a shot of `shooter` sends, decided when it is taken: `[db, residual,
    /// uniform_extra]`, the radiosity sent, what the shooter keeps, and the part of `db` sent
    /// uniformly over the node (an overshoot's ambient share). The polygons `excluded` marks
    /// (those of the shots chosen and not yet taken: the rest of the batch, the batch drawn
    /// ahead, the one parked) are left out of the ambient unshot radiosity an overshoot shares
    /// out: their power is about to be shot, and the greedy choice would have shot it first (a
    /// wall chosen while the light's shot is drawn ahead would otherwise send a share of the
    /// light's emission from a coarse hemicube).
    fn sends(&self, shooter: &Shooter, excluded: &[bool]) -> [Rgb; 3] {
        // What the shooter sends: its unshot radiosity, plus, per channel, what the
        // acceleration shoots ahead ([`Acceleration`]); the shooter keeps minus that.
        let mut db = shooter.unshot;
        let mut residual = [0.0; 3];
        // The part of `db` sent uniformly over the node whatever its unshot radiosity's
        // distribution (an overshoot's ambient share).
        let mut uniform_extra = [0.0; 3];
        let omega = self.relaxation();
        // The scene's unshot power (O(polygons)), only for a shot that overshoots.
        let mut unshot: Option<Rgb> = None;
        let rho_i = self.scene.polygons[shooter.polygon].reflectance;
        for k in 0..3 {
            // Only a shooter with positive unshot radiosity shoots ahead: a negative one is
            // paying back an earlier overshoot and shoots exactly what it holds, so its debt
            // clears instead of being renewed every time it is chosen.
            if shooter.unshot[k] <= 0.0 {
                continue;
            }
            let relax = match self.settings.accel {
                Acceleration::Plain => continue,
                Acceleration::Relax => true,
                Acceleration::Overshoot => false,
                // The first shot measures the return fraction; it decides from the second.
                Acceleration::Auto if self.history.is_empty() => continue,
                Acceleration::Auto => omega[k] > 1.0,
            };
            let extra = if relax {
                (omega[k] - 1.0) * shooter.unshot[k]
            } else {
                // Overshooting: the shooter's share rho_i * U of the ambient unshot radiosity
                // U = sum(A dB) / sum(A) / (1 - mean rho) (Cohen et al. 1988), so the
                // interreflection that would come back is sent at once.
                let u = unshot.get_or_insert_with(|| {
                    let mut u = self.hierarchy.unshot_power();
                    for (q, _) in excluded.iter().enumerate().filter(|(_, &x)| x) {
                        let p = self.hierarchy.polygon_unshot_power(q);
                        for c in 0..3 {
                            u[c] -= p[c];
                        }
                    }
                    u
                })[k];
                let ambient = u / self.total_area / (1.0 - self.mean_reflectance[k]).max(1e-6);
                uniform_extra[k] = rho_i[k] * ambient.max(0.0);
                uniform_extra[k]
            };
            db[k] += extra;
            residual[k] = -extra;
        }
        [db, residual, uniform_extra]
    }

    /// A shot chosen with others, about to be taken: what the shots taken since it was chosen
    /// delivered to its node is shot with it. Its hemicube depends on where it stands, not on
    /// what it holds, so only its power is brought up to date: its polygon (or run of pieces)
    /// push-pulled, its node's unshot radiosity read again, and what it sends decided again
    /// ([`Solver::sends`]), the polygons of the shots still chosen and not taken left out of
    /// the ambient share. Returns the new `sends`.
    fn refresh(&mut self, shooter: &mut Shooter, whole: Option<&mut WholeCut>) -> [Rgb; 3] {
        let t = Instant::now();
        match whole {
            Some(w) => {
                let mut power = [0.0; 3];
                for q in self.runs[w.run].pieces.clone() {
                    self.hierarchy.push_pull(q);
                    let a = self.hierarchy.area(q, NodeId::ROOT);
                    let db = self.hierarchy.unshot(q, NodeId::ROOT);
                    for k in 0..3 {
                        power[k] += a * db[k];
                    }
                }
                w.power = power;
                shooter.power = power;
                shooter.unshot = std::array::from_fn(|k| power[k] / w.area);
            }
            None => {
                self.hierarchy.push_pull(shooter.polygon);
                shooter.unshot = self.hierarchy.unshot(shooter.polygon, shooter.node);
                shooter.power = std::array::from_fn(|k| shooter.area * shooter.unshot[k]);
            }
        }
        self.times.push_pull += t.elapsed().as_secs_f64();
        let mut excluded = std::mem::take(&mut self.excluded);
        excluded.clear();
        excluded.resize(self.scene.polygons.len(), false);
        for p in self.pending.iter().chain(&self.ahead).chain(&self.parked) {
            self.exclude_run(&mut excluded, p);
        }
        let sends = self.sends(shooter, &excluded);
        self.excluded = excluded;
        sends
    }

    /// Marks in `excluded` the run of pieces (one polygon, or a cut polygon's pieces shot
    /// together) that `p`'s shooter belongs to.
    fn exclude_run(&self, excluded: &mut [bool], p: &Pending) {
        let pieces = self.runs[self.run_of[p.shooter.polygon] as usize]
            .pieces
            .clone();
        excluded[pieces].fill(true);
    }

    /// The leave-out decisions for `shot`, counted ([`LeftOutCounts`]), or `None` with
    /// leave-out off; and the seconds they took.
    fn cull(&mut self, shot: &Shot) -> (Option<Culling>, f64) {
        if !self.settings.hierarchy.leave_out {
            return (None, 0.0);
        }
        let t = Instant::now();
        let c = Culling::for_shot(self.scene, shot, self.plane_eps);
        self.left_out.polygons_culled += c.culled as u64;
        let faces_drawn = c.faces().iter().filter(|&&f| f).count() as u64;
        self.left_out.faces_skipped += 5 - faces_drawn;
        // The units drawn: those with a kept piece (the kept polygons are in scene order, so a
        // unit's pieces are adjacent).
        let mut drawn = 0u64;
        let mut last = None;
        for &p in &c.polygons {
            let u = self.unit_of[p as usize];
            if last != Some(u) {
                drawn += self.unit_vertices[u as usize];
                last = Some(u);
            }
        }
        self.left_out.vertices_culled += (self.vertices_total - drawn) * faces_drawn;
        if c.no_occluder && self.settings.variant.needs_occlusion() {
            self.left_out.occlusion_passes_skipped += 1;
        }
        let s = t.elapsed().as_secs_f64();
        self.left_out.cull_s += s;
        (Some(c), s)
    }

    /// Chooses the shots of a batch: the greedy shooter, passing over the polygons of
    /// `taken` (shots chosen and not yet taken) and their runs of pieces, then (up to
    /// [`SolveSettings::batch`], what the hemicube's attachment holds at its resolution, and
    /// the shots left) the next greedy shooters of the same state on other polygons (and runs)
    /// at the same resolution with at least [`Solver::BATCH_POWER`] of the first's power.
    /// Empty when nothing (else) is left to shoot, no shot is left, or `taken` holds a heavy
    /// shot.
    fn choose_batch(&mut self, taken: &[Pending]) -> Vec<Pending> {
        let left = self.shots_left(self.pending.len() + taken.len());
        // At the shot limit the batch that would be drawn ahead of `taken` is still chosen (to
        // be parked, [`Solver::draw_ahead`]), as a solve with more shots to go chooses it.
        let left = if left == 0 && !taken.is_empty() {
            usize::MAX
        } else {
            left
        };
        // Nothing is drawn ahead of a heavy shot ([`SolveSettings::draw_ahead`]): the light's
        // shots and the first bounces move too much power for the next choice to be made
        // without them (the Cornell box took 18 % more shots when they were).
        if left == 0 || taken.iter().any(|t| t.heavy) {
            return Vec::new();
        }
        let mut excluded = std::mem::take(&mut self.excluded);
        excluded.clear();
        excluded.resize(self.scene.polygons.len(), false);
        for p in taken {
            self.exclude_run(&mut excluded, p);
        }
        let mut batch = Vec::new();
        let strength = |p: &Pending| p.shooter.power.iter().sum::<f64>().abs();
        // Drawn ahead of `taken`, the batch starts only with a shooter as strong as `taken`'s
        // batch would take: a weak one would shoot early what the strong shots are about to
        // add to (the light's nodes are shot one after another, not between the walls').
        let ahead_floor = taken
            .first()
            .map_or(0.0, |t| Self::BATCH_POWER * strength(t));
        let first = self
            .select(&excluded)
            .filter(|f| taken.is_empty() || strength(f) >= ahead_floor);
        if let Some(first) = first {
            let res = first.shot.res;
            let limit = self
                .settings
                .batch
                .min(self.hemicube.batch_capacity(res))
                .min(left);
            let floor = Self::BATCH_POWER * strength(&first);
            self.exclude_run(&mut excluded, &first);
            batch.push(first);
            while batch.len() < limit {
                let Some(next) = self.select(&excluded) else {
                    break;
                };
                if next.shot.res != res || strength(&next) < floor {
                    // Its choice was made for nothing; its seconds count with the batch's.
                    batch[0].select_s += next.select_s;
                    break;
                }
                self.exclude_run(&mut excluded, &next);
                batch.push(next);
            }
        }
        self.excluded = excluded;
        batch
    }

    /// The shots of `batch` with their culling ([`Solver::cull`]), for the hemicube, and each
    /// one's [`Drawn`] (timing still to come).
    fn batch_shots(&mut self, batch: &mut [Pending]) -> Vec<(Shot, Option<Culling>)> {
        let mut shots = Vec::with_capacity(batch.len());
        for (k, p) in batch.iter_mut().enumerate() {
            let (c, cull_s) = self.cull(&p.shot);
            shots.push((p.shot.clone(), c.clone()));
            p.drawn = Some(Drawn {
                index: k,
                culling: c,
                cull_s,
                render_s: 0.0,
                timing: RenderTiming::default(),
            });
        }
        shots
    }

    /// Gives each shot of a drawn batch its share of the batch's seconds (`render_s` of the
    /// caller's wait, the GPU's `timing`) and queues them to be taken.
    fn queue_drawn(&mut self, batch: Vec<Pending>, render_s: f64, timing: RenderTiming) {
        let n = batch.len() as f64;
        let share = RenderTiming {
            raster_s: timing.raster_s / n,
            readback_s: timing.readback_s / n,
            wait_s: timing.wait_s / n,
        };
        for mut p in batch {
            if let Some(d) = &mut p.drawn {
                d.render_s = render_s / n;
                d.timing = share;
            }
            self.pending.push_back(p);
        }
    }

    /// Chooses the next shots ([`Solver::choose_batch`]) and queues them for
    /// [`Solver::take`]: several drawn together in one submission
    /// ([`Hemicube::render_batch`]), their pixels in `batch_pixels`; one alone is drawn when
    /// taken. With [`SolveSettings::draw_ahead`] the batch drawn ahead is collected instead,
    /// and the next one chosen and submitted before this one's shots are taken. False when
    /// nothing is left to shoot.
    fn draw_batch(&mut self) -> Result<bool> {
        if self.settings.draw_ahead && self.hemicube.draws_ahead() {
            return self.draw_ahead();
        }
        // A parked batch was chosen before the last shot was taken: drawn as a batch, so that
        // each of its shots sends what its node holds when taken.
        let parked = !self.parked.is_empty();
        let mut batch = self.parked_or_chosen();
        if batch.is_empty() {
            self.stopped = Some(StopReason::NothingToShoot);
            return Ok(false);
        }
        if batch.len() == 1 && !parked {
            self.pending.extend(batch);
            return Ok(true);
        }
        let shots = self.batch_shots(&mut batch);
        let t = Instant::now();
        self.batch_pixels.clear();
        let timing = self.hemicube.render_batch(&shots, &mut self.batch_pixels)?;
        self.queue_drawn(batch, t.elapsed().as_secs_f64(), timing);
        Ok(true)
    }

    /// [`Solver::draw_batch`] drawing ahead: collects the batch in flight (chosen and
    /// submitted now when there is none), then chooses the next from the state before this
    /// one's shots, passing over their polygons (they are not yet marked shot), and submits
    /// it, so the hemicube draws it while this one's shots are decoded and delivered.
    fn draw_ahead(&mut self) -> Result<bool> {
        if self.ahead.is_empty() {
            let mut batch = self.parked_or_chosen();
            if batch.is_empty() {
                self.stopped = Some(StopReason::NothingToShoot);
                return Ok(false);
            }
            let shots = self.batch_shots(&mut batch);
            self.hemicube.submit_batch(&shots)?;
            self.ahead = batch;
        }
        let batch = std::mem::take(&mut self.ahead);
        let t = Instant::now();
        self.batch_pixels.clear();
        let timing = self.hemicube.collect_batch(&mut self.batch_pixels)?;
        let render_s = t.elapsed().as_secs_f64();
        let mut next = self.choose_batch(&batch);
        if !next.is_empty() {
            if self.shots_left(batch.len()) == 0 {
                // Chosen at the shot limit, as a solve with shots to go chooses it, and kept
                // for a resumed solve, not drawn.
                self.parked = next;
            } else {
                let shots = self.batch_shots(&mut next);
                self.hemicube.submit_batch(&shots)?;
                self.ahead = next;
            }
        }
        self.queue_drawn(batch, render_s, timing);
        Ok(true)
    }

    /// The batch parked when the solve last stopped (at most the shots left of it), or else a
    /// new one ([`Solver::choose_batch`]).
    fn parked_or_chosen(&mut self) -> Vec<Pending> {
        if self.parked.is_empty() {
            return self.choose_batch(&[]);
        }
        let left = self.shots_left(0);
        let mut batch = std::mem::take(&mut self.parked);
        batch.truncate(left.max(1));
        batch
    }

    /// Shots the shot limit leaves after those taken and `chosen` more.
    fn shots_left(&self, chosen: usize) -> usize {
        self.settings
            .shot_limit()
            .saturating_sub(self.history.len() + chosen)
    }

    /// At a stop: parks the batch drawn ahead (waiting for it: its pixels are drawn again when
    /// the solve goes on), so that a solve that goes on, or is saved and resumed, takes it
    /// next as one that had not stopped would. The rest of a batch being taken is dropped
    /// (its pixels went with that batch), and with it what was chosen ahead of it. Their
    /// shooters were not marked, so nothing is lost.
    fn park_chosen(&mut self) -> Result<()> {
        let rest_dropped = !self.pending.is_empty();
        self.pending.clear();
        if !self.ahead.is_empty() {
            // Nothing pending reads the pixels of the last batch any more.
            self.batch_pixels.clear();
            self.hemicube.collect_batch(&mut self.batch_pixels)?;
            self.parked = std::mem::take(&mut self.ahead);
            for p in &mut self.parked {
                p.drawn = None;
            }
        }
        if rest_dropped {
            self.parked.clear();
        }
        Ok(())
    }

    /// Takes one chosen shot: draws it unless its batch did, decodes its links, delivers its
    /// power and marks it shot.
    fn take(&mut self, p: Pending) -> Result<()> {
        let Pending {
            start,
            select_s,
            push_pull_s: pp,
            mut shooter,
            mut whole,
            mut shot,
            node_centre,
            mut drawn,
            strong,
            heavy: _,
        } = p;
        let res = shot.res;
        // A shot alone is taken right after its choice, from the state it was chosen in.
        let sends = if drawn.is_some() {
            self.refresh(&mut shooter, whole.as_mut())
        } else {
            self.sends(&shooter, &[])
        };
        // A shot of a batch was chosen and drawn with the others: its time is its own choice,
        // its share of the batch's culling and drawing, and what it takes from here, so the
        // shots' times add up to the solve's and its timeline spans end where it ends.
        let resumed = Instant::now();
        let shared = drawn.as_ref().map_or(0.0, |d| d.cull_s + d.render_s);
        let start_s = if drawn.is_some() {
            (resumed.duration_since(self.epoch).as_secs_f64() - select_s - shared).max(0.0)
        } else {
            start.duration_since(self.epoch).as_secs_f64()
        };
        let leave_out = self.settings.hierarchy.leave_out;
        let (mut cull_s, mut render_s, mut raster_s, mut readback_s, mut decode_s) =
            (0.0, 0.0, 0.0, 0.0, 0.0);
        let n = pixel_count(res);
        let decode = loop {
            // The batch's drawing the first time; alone (and after a recentring) here.
            let (culling, readback) = match drawn.take() {
                Some(d) => {
                    cull_s += d.cull_s;
                    render_s += d.render_s;
                    let pixels = &self.batch_pixels[d.index * n..(d.index + 1) * n];
                    let readback = Readback {
                        res,
                        pixels,
                        timing: d.timing,
                    };
                    (d.culling, readback)
                }
                None => {
                    let (culling, s) = self.cull(&shot);
                    cull_s += s;
                    let render_start = Instant::now();
                    let readback = match &culling {
                        Some(c) => self.hemicube.render_culled(&shot, c)?,
                        None => self.hemicube.render(&shot)?,
                    };
                    render_s += render_start.elapsed().as_secs_f64();
                    (culling, readback)
                }
            };
            raster_s += readback.timing.raster_s;
            readback_s += readback.timing.readback_s;
            self.times.raster += readback.timing.raster_s;
            self.times.readback += readback.timing.readback_s;
            self.times.wait += readback.timing.wait_s;

            let t = Instant::now();
            let occlusion = !culling.as_ref().is_some_and(|c| c.no_occluder);
            self.decoder.prepare(shot.res)?;
            self.decoder.set_refine(if strong {
                self.settings.refine_links.max(self.settings.refine_strong)
            } else {
                self.settings.refine_links
            });
            let decode = self.decoder.decode_with(
                &readback,
                &shot,
                &self.hierarchy,
                self.scene,
                self.settings.variant,
                occlusion,
                &mut self.links,
            );
            decode_s += t.elapsed().as_secs_f64();
            // A shot from its power's centroid that sees (almost) no receiver stands in a
            // pocket no light reaches: above a lamp's back, under a slab's. A coarse link put
            // power there that belongs to the node's visible part; sent from there it would
            // all leave the scene. It is shot again from the node's centre.
            if shot.centre != node_centre && decode.covered < Self::SEES_NOTHING {
                shot.centre = node_centre;
                self.recentred += 1;
                continue;
            }
            break decode;
        };
        self.times.decode += decode_s;

        let t = Instant::now();
        let [db, residual, uniform_extra] = sends;
        // Energy closure. The links' form factors deliver `link_sum / A_shooter` of the shot;
        // the pixels say `covered` of the hemisphere saw a receiver (their delta form factors).
        // Both are estimates: the links miss nodes no pixel centre hit and carry the midpoint
        // rule's error along contact edges; the pixels miss sub-pixel receivers (a thin strip
        // in the horizon rows). The shot delivers the larger, never more than all it sent:
        // `delivered = min(1, max(covered, link_sum / A_shooter))`, the links scaled to it;
        // what is left leaves the scene. Inside a closed box `covered` is 1, so each shot
        // delivers exactly what it sends.
        let a_s = shooter.area;
        // A black receiver only absorbs: its pixels say how much (leave-out keeps it as one
        // root node, whose centre's analytic value stands for nothing).
        let black = |p: usize| self.scene.polygons[p].reflectance == [0.0; 3];
        let ff = |l: &Link| {
            if black(l.polygon) {
                l.pixel_ff
            } else {
                l.form_factor
            }
        };
        // Each link's node area, looked up once for the sum and the update.
        self.link_areas.clear();
        self.link_areas.extend(
            self.links
                .iter()
                .map(|l| self.hierarchy.area(l.polygon, l.node)),
        );
        let link_sum: f64 = self
            .links
            .iter()
            .zip(&self.link_areas)
            .filter(|(l, _)| ff(l) > 0.0)
            .map(|(l, &a)| a * ff(l))
            .sum();
        let covered = decode.covered.clamp(0.0, 1.0);
        let linked = link_sum / a_s;
        let (scale, delivered) = if !self.settings.closure {
            (1.0, linked)
        } else if link_sum > 0.0 {
            let delivered = covered.max(linked).min(1.0);
            (delivered / linked, delivered)
        } else {
            (1.0, 0.0)
        };
        let escaped_fraction = if self.settings.closure {
            1.0 - delivered
        } else {
            1.0 - covered
        };
        self.weigh_links(&shooter, whole.as_ref(), db, uniform_extra);
        let mut returned = [0.0; 3];
        let mut received_ff = 0.0;
        let mut capped = 0.0;
        for (i, (link, &a)) in self.links.iter().zip(&self.link_areas).enumerate() {
            let rho = self.scene.polygons[link.polygon].reflectance;
            if rho == [0.0; 3] {
                // Absorbed: counted as received, nothing to update.
                let f = ff(link);
                if f > 0.0 {
                    received_ff += a * f * scale;
                    if leave_out {
                        self.left_out.updates_skipped += 1;
                    }
                }
                continue;
            }
            if link.form_factor <= 0.0 {
                continue;
            }
            // With closure no receiver takes more than a whole hemisphere of the shooter
            // (`F <= 1`): the scale can ask for more where the pixels see a near receiver that
            // its links undervalue (a bookcase's back 5 cm from a wall); the excess leaves the
            // scene as the rest of the closure's deficit does.
            let scaled = link.form_factor * scale;
            let f = if self.settings.closure {
                scaled.min(1.0)
            } else {
                scaled
            };
            capped += a * (scaled - f);
            received_ff += a * f;
            for k in 0..3 {
                returned[k] += rho[k] * a * f;
            }
            let w = self.link_weights.get(i).copied().unwrap_or([1.0; 3]);
            let d: Rgb = std::array::from_fn(|k| rho[k] * db[k] * w[k] * f);
            self.hierarchy.add_unpushed(link.polygon, link.node, d);
        }
        for k in 0..3 {
            self.sent_returned[0][k] += a_s * db[k].abs();
            self.sent_returned[1][k] += db[k].abs() * returned[k];
        }
        let sent: Rgb = std::array::from_fn(|k| a_s * db[k]);
        let received: Rgb = std::array::from_fn(|k| received_ff * db[k]);
        let escaped_fraction = escaped_fraction + capped / a_s;
        let escaped: Rgb = std::array::from_fn(|k| escaped_fraction * a_s * db[k]);
        match &whole {
            Some(w) => {
                for q in self.runs[w.run].pieces.clone() {
                    self.hierarchy.mark_shot_leaving(q, NodeId::ROOT, residual);
                }
            }
            None => {
                self.hierarchy
                    .mark_shot_leaving(shooter.polygon, shooter.node, residual);
            }
        }
        self.measure_stop();
        let update_s = t.elapsed().as_secs_f64();
        self.times.update += update_s;
        self.times.total += select_s + shared + resumed.elapsed().as_secs_f64();
        if let Some(trace) = &mut self.trace {
            trace.push(ShotTrace {
                start_s,
                select_s,
                push_pull_s: pp,
                cull_s,
                render_s,
                raster_s,
                readback_s,
                decode_s,
                update_s,
            });
        }

        let record = ShotRecord {
            index: self.history.len(),
            polygon: shooter.polygon,
            level: shooter.node.level,
            pieces: whole
                .as_ref()
                .map_or(1, |w| self.runs[w.run].pieces.len() as u32),
            res,
            links: self.links.len(),
            power: shooter.power,
            unshot_fraction: self.unshot_fraction(),
            time_s: self.times.total,
            decode,
            sent,
            received,
            escaped,
            closure_scale: scale,
        };
        self.history.push(record);
        Ok(())
    }

    /// The run of a cut polygon's pieces that `shooter` should shoot with
    /// ([`SolveSettings::whole_cuts`]): the shooter is a piece's root, the polygon is narrower
    /// than twice the shooter size across the cut, and the run holds more than the piece.
    /// The run's unshot power has the sign of the piece's (a piece paying back an
    /// overshoot's debt is not turned into a shot of its neighbours' power) and is not a
    /// strong shooter's (which is shot finer, not coarser). Pieces may differ in sign: the
    /// run sends its mean and every piece keeps the same residual, so the power identity
    /// holds whatever each held. Push-pulls the run's pieces and returns the seconds that
    /// took beside the run. `None`: shoot `shooter` alone.
    fn whole_cut(&mut self, shooter: &Shooter) -> (Option<WholeCut>, f64) {
        if !self.settings.whole_cuts || shooter.node != NodeId::ROOT || shooter.near_levels > 0 {
            return (None, 0.0);
        }
        let run = self.run_of[shooter.polygon] as usize;
        let pieces = self.runs[run].pieces.clone();
        if pieces.len() < 2 {
            return (None, 0.0);
        }
        let mut power = [0.0; 3];
        let mut area = 0.0;
        let t = Instant::now();
        for q in pieces.clone() {
            self.hierarchy.push_pull(q);
            let a = self.hierarchy.area(q, NodeId::ROOT);
            let db = self.hierarchy.unshot(q, NodeId::ROOT);
            area += a;
            for k in 0..3 {
                power[k] += a * db[k];
            }
        }
        let pp = t.elapsed().as_secs_f64();
        let strong = self.settings.hierarchy.strong_fraction;
        let total = self.hierarchy.unshot_power_abs();
        let (sum, own) = (power.iter().sum::<f64>(), shooter.power.iter().sum::<f64>());
        if sum * own <= 0.0 || (strong > 0.0 && sum.abs() >= strong * total) {
            return (None, pp);
        }
        (Some(WholeCut { run, power, area }), pp)
    }

    /// Where a run's unshot power lies: its pieces' power centroids
    /// ([`Hierarchy::power_centroid`]) weighted by their positive unshot power.
    fn pieces_power_centroid(&self, w: &WholeCut) -> Option<glam::DVec3> {
        let mut sum = glam::DVec3::ZERO;
        let mut weight = 0.0;
        for q in self.runs[w.run].pieces.clone() {
            let poly = &self.scene.polygons[q];
            let power = self.hierarchy.area(q, NodeId::ROOT)
                * self.hierarchy.unshot(q, NodeId::ROOT).iter().sum::<f64>();
            if power <= 0.0 {
                continue;
            }
            let Some((a, b)) = self.hierarchy.power_centroid(q, NodeId::ROOT) else {
                continue;
            };
            sum += power * poly.point(a, b);
            weight += power;
        }
        (weight > 0.0).then(|| sum / weight)
    }

    /// Fills `link_weights` for this shot's links ([`spread`]), or leaves it empty when no link
    /// is weighted: with power-centroid shots on, the links of a node whose unshot radiosity
    /// varies take it where it lies (near ones by its parts, far ones by the first-order term
    /// of that), and every link is then scaled so the shot delivers what its unweighted links
    /// would. `db` is what the shot sends, of which `uniform_extra` is sent uniformly (an
    /// overshoot's share), so only the rest is weighted.
    fn weigh_links(
        &mut self,
        shooter: &Shooter,
        whole: Option<&WholeCut>,
        db: Rgb,
        uniform_extra: Rgb,
    ) {
        self.link_weights.clear();
        if !self.settings.power_centroid {
            return;
        }
        let parts = match whole {
            Some(w) => {
                let run = &self.runs[w.run];
                ShooterParts::of_pieces(
                    &self.hierarchy,
                    &self.scene.polygons,
                    run.pieces.clone(),
                    shooter.unshot,
                    &run.corners,
                    run.normal,
                )
            }
            None => {
                let poly = &self.scene.polygons[shooter.polygon];
                ShooterParts::of(&self.hierarchy, poly, shooter.polygon, shooter.node)
            }
        };
        let Some(parts) = parts else {
            return;
        };
        self.link_af.clear();
        let mut any = false;
        for (link, &a) in self.links.iter().zip(&self.link_areas) {
            let receiver = &self.scene.polygons[link.polygon];
            let delivers = receiver.reflectance != [0.0; 3] && link.form_factor > 0.0;
            let w = if delivers {
                parts.weight(link.node.centre(receiver), receiver.normal)
            } else {
                None
            };
            any |= w.is_some();
            self.link_weights.push(w.unwrap_or([1.0; 3]));
            self.link_af
                .push(if delivers { a * link.form_factor } else { 0.0 });
        }
        if !any {
            self.link_weights.clear();
            return;
        }
        spread::normalise(&mut self.link_weights, &self.link_af);
        // Only the part of `db` that follows the node's distribution is weighted.
        let share: Rgb = std::array::from_fn(|k| {
            if db[k] != 0.0 {
                (db[k] - uniform_extra[k]) / db[k]
            } else {
                0.0
            }
        });
        for w in &mut self.link_weights {
            for k in 0..3 {
                w[k] = 1.0 + share[k] * (w[k] - 1.0);
            }
        }
    }

    /// Shoots until a stop condition holds, calling `progress` after each shot.
    pub fn run(&mut self, mut progress: impl FnMut(&ShotRecord)) -> Result<()> {
        while !self.done() {
            match self.step()? {
                Some(r) => progress(r),
                None => break,
            }
        }
        Ok(())
    }

    /// Push-pulls every polygon so every node's B is current (before output).
    pub fn finish(&mut self) {
        let t = Instant::now();
        self.leaf_magnitude = Some(self.hierarchy.leaf_unshot_magnitude());
        self.hierarchy.push_pull_all();
        let s = t.elapsed().as_secs_f64();
        self.times.push_pull += s;
        self.times.total += s;
    }

    /// Records a [`ShotTrace`] for every shot from now on (a few clock reads per shot).
    pub fn enable_trace(&mut self) {
        self.trace.get_or_insert_with(Vec::new);
    }

    /// The recorded timelines (empty unless [`Solver::enable_trace`] was called).
    pub fn trace(&self) -> &[ShotTrace] {
        self.trace.as_deref().unwrap_or(&[])
    }

    /// The hemicube pass the solver renders with.
    pub fn hemicube(&self) -> &H {
        &self.hemicube
    }

    /// The hemicube pass, for a render outside the solve (a discarded warm-up).
    pub fn hemicube_mut(&mut self) -> &mut H {
        &mut self.hemicube
    }

    /// The hemicube pass and the hierarchy together, for a render decoded outside the solve.
    pub fn hemicube_and_hierarchy(&mut self) -> (&mut H, &Hierarchy) {
        (&mut self.hemicube, &self.hierarchy)
    }

    /// The links of the last shot (for tests and diagnostics).
    pub fn last_links(&self) -> &[Link] {
        &self.links
    }
}

#[cfg(test)]
#[path = "solver_tests.rs"]
mod tests;

/// Saving and resuming a solve ([`crate::solution`]).
impl<H: Hemicube> Solver<'_, H> {
    /// The solver's own state that a resumed solve needs to continue exactly: the reference
    /// power that picks each shot's resolution, the relaxation's sent and returned sums, the
    /// shot history (its length is the shot count the stop rule counts), the stage times and
    /// the left-out counters. The hierarchy's state is [`Hierarchy::export_state`].
    pub fn export_state(&self) -> crate::solution::SolverState {
        crate::solution::SolverState {
            reference_power: self.reference_power,
            sent_returned: self.sent_returned,
            times: self.times,
            left_out: self.left_out,
            history: self.history.clone(),
            chosen: self
                .parked
                .iter()
                .chain(&self.ahead)
                .map(Pending::chosen)
                .collect(),
        }
    }

    /// Tests: the first shot's power taken as `power` before any shot, so that every shot
    /// below a 64th of it is weak ([`SolveSettings::draw_ahead`]).
    #[cfg(test)]
    pub(crate) fn assume_first_shot_power(&mut self, power: f64) {
        self.reference_power = Some(power);
    }

    /// Restores `state` (from [`Solver::export_state`] of a solve of the same scene and
    /// settings) into this solver, which must not have shot yet; restore the hierarchy with
    /// [`Hierarchy::restore_state`]. [`Error::Mismatch`] when the solver has shot or a recorded
    /// shot names a polygon the scene lacks; `self` is then unchanged.
    pub fn restore_state(&mut self, state: crate::solution::SolverState) -> Result<()> {
        if !self.history.is_empty() {
            return Err(Error::Mismatch(format!(
                "cannot restore a saved solve into a solver that has shot {} times",
                self.history.len()
            )));
        }
        let count = self.scene.polygons.len();
        if let Some(r) = state.history.iter().find(|r| r.polygon >= count) {
            return Err(Error::Mismatch(format!(
                "saved shot {} names polygon {}, the scene has {count}",
                r.index, r.polygon
            )));
        }
        for c in &state.chosen {
            let p = c.shooter.polygon;
            if p >= count {
                return Err(Error::Mismatch(format!(
                    "a saved chosen shot names polygon {p}, the scene has {count}"
                )));
            }
            if c.shot.polygon != p {
                return Err(Error::Mismatch(format!(
                    "a saved chosen shot of polygon {p} draws its hemicube from polygon {}",
                    c.shot.polygon
                )));
            }
            let n = c.shooter.node;
            let side = 1u64 << n.level.min(63);
            if n.level > self.hierarchy.depth(p)
                || u64::from(n.x) >= side
                || u64::from(n.y) >= side
                || c.shot.node != n
            {
                return Err(Error::Mismatch(format!(
                    "a saved chosen shot names node ({}, {}) at level {} of polygon {p}, which \
                     is {} levels deep",
                    n.x,
                    n.y,
                    n.level,
                    self.hierarchy.depth(p)
                )));
            }
            if let Some(WholeCut { run, .. }) = c.whole {
                if self.runs.get(run).is_none_or(|r| !r.pieces.contains(&p)) {
                    return Err(Error::Mismatch(format!(
                        "a saved chosen shot of polygon {p} names run {run}, which does not \
                         hold it"
                    )));
                }
            }
        }
        self.reference_power = state.reference_power;
        self.sent_returned = state.sent_returned;
        self.times = state.times;
        self.left_out = state.left_out;
        self.history = state.history;
        self.parked = state.chosen.into_iter().map(Pending::restored).collect();
        self.measure_stop();
        Ok(())
    }
}
