//! The accuracy/speed sweep behind `miprad bench` (issue 5): every configuration of form-factor
//! variant, hemicube resolution, LOD bias and edge-angle mode is solved on one device, and at
//! checkpoints (shot counts 1, 2, 4, ...) its error against the independent CPU reference
//! ([`crate::reference`]) is recorded against its cumulative solve time.
//!
//! Invariants of a measurement:
//! - `time_s` is the solver's own cumulative time
//!   ([`StageTimes::total`](crate::radiosity::solver::StageTimes::total)): shooter choice with its
//!   push-pull, hemicube render and readback, decode and update. The checkpoint's work (a
//!   push-pull of every polygon and the comparison) is not in it; the push-pull's cost, which a
//!   user who wants to see the solution at that point pays once, is recorded beside it as
//!   `finish_s`. Push-pull only moves pending `dI` into `B`/`dB`, so a checkpoint changes neither
//!   the solution nor the later shots.
//! - Each configuration gets a fresh [`Hierarchy`], hemicube pass and [`Solver`]; before its
//!   first shot one hemicube is rendered and discarded, because lavapipe compiles a pipeline's
//!   shaders on its first draw (several ms, which would otherwise land in shot 1's time).
//! - The solution is compared at the reference's level: for polygon `p` and a reference node at
//!   level `L`, the hierarchy's pulled `B` of that node when `L <= depth(p)`, else of its
//!   ancestor at `depth(p)` (a leaf of `p`, constant over the finer node).
//!
//! Two error measures, both area-weighted RMS and max of the channel-averaged relative error:
//! - **all patches** ([`reference::compare`], the issue's measure): every reference patch counts.
//!   Where the reference is dark (its denominator floor is 1e-6 of the scene's mean) any light
//!   the solution puts there counts a relative error of up to ~1e6, so a few patches can
//!   dominate. In the Cornell box they are the floor patches whose centre lies under a block and
//!   the ceiling patches behind the light: the reference takes each patch's value at its centre
//!   (0 there), while the solution's pulled mean includes the lit part of the patch.
//! - **lit patches** ([`lit_error`]): the same over the reference patches whose radiosity is at
//!   least [`LIT_FRACTION`] of the scene's mean, with the excluded (dark) area reported.
//!
//! Outputs (all written with [`write_atomic`]): `results.csv` (one row per checkpoint),
//! `pareto.md` (the Pareto fronts in time and RMS error, plus the comparisons the paper's
//! claims need) and `error_vs_time.svg` (log-log, one colour per variant, a panel per measure).

use crate::error::{Error, Result, Setting};
use crate::radiosity::decode::Variant;
use crate::radiosity::formfactor::AcosMode;
use crate::radiosity::hierarchy::{Hierarchy, HierarchySettings};
use crate::radiosity::node::NodeId;
use crate::output::write_atomic;
use crate::radiosity::solver::SolveSettings;
use crate::reference::{self, ErrorStats, Reference, ReferenceSettings, ReferenceStats};
use crate::scene::{Rgb, Scene};
use crate::session::Session;
use crate::vk::Gpu;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// A reference patch is *lit* when its channel-averaged radiosity is at least this fraction of
/// the scene's area-weighted mean.
pub const LIT_FRACTION: f64 = 1e-2;

/// The default reference keeps at most this many patches (form factors cost `patches^2`).
pub const REFERENCE_PATCH_BUDGET: usize = 4096;

/// One point of the sweep: the settings that differ between configurations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Config {
    pub variant: Variant,
    /// Largest hemicube resolution (`--hemicube`); the strongest shooter gets it.
    pub max_res: u32,
    /// Smallest hemicube resolution (`--hemicube-min`).
    pub min_res: u32,
    pub lod_bias: f32,
    pub acos: AcosMode,
}

/// `exact` or `table`, as the CLI spells it.
pub fn acos_name(a: AcosMode) -> &'static str {
    match a {
        AcosMode::Exact => "exact",
        AcosMode::Table => "table",
    }
}

impl Config {
    /// A sweep point with `min_res = max_res / 4` (the CLI's default ratio, 256/64), so every
    /// resolution keeps the same range of per-shot resolutions below it.
    pub fn new(variant: Variant, max_res: u32, lod_bias: f32, acos: AcosMode) -> Config {
        let min_res = ((max_res / 4).max(8) & !1).min(max_res);
        Config {
            variant,
            max_res,
            min_res,
            lod_bias,
            acos,
        }
    }

    /// `hybrid-clamp R256 bias 1.5 table`.
    pub fn label(&self) -> String {
        format!(
            "{} R{} bias {}{}",
            self.variant.name(),
            self.max_res,
            self.lod_bias,
            if self.acos == AcosMode::Table {
                " table"
            } else {
                ""
            }
        )
    }

    /// `base` with this configuration's settings.
    pub fn settings(&self, base: &SolveSettings) -> SolveSettings {
        let mut s = base.clone();
        s.variant = self.variant;
        s.max_res = self.max_res;
        s.min_res = self.min_res;
        s.lod_bias = self.lod_bias;
        s.acos = self.acos;
        s
    }
}

/// What to sweep and where to write.
#[derive(Clone, Debug)]
pub struct BenchSettings {
    /// The CI-sized sweep (informational once `configs` and `checkpoints` are filled).
    pub quick: bool,
    /// Where `results.csv`, `pareto.md` and `error_vs_time.svg` go (created if missing).
    pub out_dir: PathBuf,
    pub reference: ReferenceSettings,
    /// Where the reference is cached (see [`reference::solve_cached`]).
    pub cache_dir: PathBuf,
    pub configs: Vec<Config>,
    /// Shot counts at which the error is measured, ascending; the last is the shot cap.
    pub checkpoints: Vec<usize>,
    /// A configuration also stops (with a checkpoint) once its unshot power is at most this
    /// fraction of the emitted power.
    pub until: f64,
    /// Render and discard one hemicube per configuration before its first shot.
    pub warm_up: bool,
    /// The hierarchy of every configuration; `None`: [`HierarchySettings::for_scene`].
    pub hierarchy: Option<HierarchySettings>,
}

impl BenchSettings {
    /// The standard sweep ([`BenchSettings::sweep`]) on `scene`, checkpoints at powers of two
    /// up to 4096 shots (quick: 256), stopping at unshot 1e-3 of emitted (quick: 1e-2); the
    /// reference from [`BenchSettings::default_reference`].
    pub fn new(scene: &Scene, quick: bool, out_dir: PathBuf, cache_dir: PathBuf) -> BenchSettings {
        let cap = if quick { 256 } else { 4096 };
        BenchSettings {
            quick,
            out_dir,
            reference: BenchSettings::default_reference(scene, quick),
            cache_dir,
            configs: BenchSettings::sweep(quick),
            checkpoints: powers_of_two(cap),
            until: if quick { 1e-2 } else { 1e-3 },
            warm_up: true,
            hierarchy: None,
        }
    }

    /// The finest level up to 4 (quick: 3) whose patches stay within
    /// [`REFERENCE_PATCH_BUDGET`], with 256 visibility rays per pair (quick: 128), receivers
    /// averaged over 2^(5 - level) squared points (at most 8 x 8): on the Cornell box level 4
    /// with 2 x 2 points.
    pub fn default_reference(scene: &Scene, quick: bool) -> ReferenceSettings {
        let n = scene.polygons.len().max(1);
        let top = if quick { 3 } else { 4 };
        let level = (0..=top)
            .rev()
            .find(|&l| n << (2 * l) <= REFERENCE_PATCH_BUDGET)
            .unwrap_or(0);
        ReferenceSettings {
            level,
            rays: if quick { 128 } else { 256 },
            // Receivers valued as means over 2^(5 - level) squared points: the quadrature of
            // level 5 whatever the patch budget allows (centre values left patches under the
            // Cornell blocks dark and made the room's level-1 floor half as bright as its mean).
            receiver_points: 1 << (5 - level.min(5)).min(3),
            ..ReferenceSettings::default()
        }
    }

    /// Every variant at every resolution (64, 128, 256; quick: 64, 128) and LOD bias (0, 0.5,
    /// 1.5, 2.5; quick: 0.5, 1.5) with exact angles, plus hybrid-clamp with the acos table at
    /// R = 128 and every bias (the table at one resolution only, to bound the sweep).
    ///
    /// The biases: 0.5 is the solver's default (it turns nearest-mip rounding into a floor, so
    /// no node falls between pixel centres); 0 shows the nodes lost without it; +1 is one level
    /// coarser.
    pub fn sweep(quick: bool) -> Vec<Config> {
        let (res, bias): (&[u32], &[f32]) = if quick {
            (&[64, 128], &[0.5, 1.5])
        } else {
            (&[64, 128, 256], &[0.0, 0.5, 1.5, 2.5])
        };
        let mut out = Vec::new();
        for v in Variant::ALL {
            for &r in res {
                for &b in bias {
                    out.push(Config::new(v, r, b, AcosMode::Exact));
                }
            }
        }
        for &b in bias {
            out.push(Config::new(Variant::HybridClamp, 128, b, AcosMode::Table));
        }
        out
    }

    /// The shot cap: the last checkpoint.
    pub fn max_shots(&self) -> usize {
        self.checkpoints.last().copied().unwrap_or(1)
    }

    fn validate(&self) -> Result<()> {
        if self.configs.is_empty() {
            return Err(Error::setting(Setting::BenchSweep, "the sweep has no configurations"));
        }
        if self.checkpoints.is_empty()
            || self.checkpoints[0] == 0
            || self.checkpoints.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(Error::setting(
                Setting::BenchMaxShots,
                format!(
                    "checkpoints {:?} must be positive and strictly ascending",
                    self.checkpoints
                ),
            ));
        }
        if !(self.until.is_finite() && (0.0..1.0).contains(&self.until)) {
            return Err(Error::setting(
                Setting::Until,
                format!("{} must be in [0, 1)", self.until),
            ));
        }
        Ok(())
    }
}

/// 1, 2, 4, ... up to `cap`, and `cap` itself.
pub fn powers_of_two(cap: usize) -> Vec<usize> {
    let mut v: Vec<usize> = std::iter::successors(Some(1usize), |n| n.checked_mul(2))
        .take_while(|&n| n <= cap)
        .collect();
    if cap > 0 && v.last() != Some(&cap) {
        v.push(cap);
    }
    v
}

/// The error over the lit reference patches (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LitError {
    pub rms_rel_error: f64,
    pub max_rel_error: f64,
    /// Area of the dark (excluded) patches over the scene's area.
    pub dark_area_fraction: f64,
}

/// Which error measure a table or plot uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Measure {
    /// [`reference::compare`] over every reference patch.
    All,
    /// [`lit_error`]: patches the reference lights at [`LIT_FRACTION`] of the mean or more.
    Lit,
}

impl Measure {
    pub const BOTH: [Measure; 2] = [Measure::Lit, Measure::All];

    pub fn title(self) -> &'static str {
        match self {
            Measure::All => "all reference patches",
            Measure::Lit => "lit reference patches",
        }
    }
}

/// The error of one configuration after `shots` shots.
#[derive(Clone, Debug, Serialize)]
pub struct Checkpoint {
    /// Index into [`BenchSummary::configs`].
    pub config: usize,
    pub shots: usize,
    /// Cumulative solve time, checkpoint work excluded (see the module doc).
    pub time_s: f64,
    pub unshot_fraction: f64,
    /// Over all patches ([`reference::compare`]).
    pub error: ErrorStats,
    /// Over the lit patches.
    pub lit: LitError,
    /// Seconds of this checkpoint's push-pull of every polygon (what `Solver::finish` adds).
    pub finish_s: f64,
}

impl Checkpoint {
    /// `(rms, max)` relative error under `m`.
    pub fn errors(&self, m: Measure) -> (f64, f64) {
        match m {
            Measure::All => (self.error.rms_rel_error, self.error.max_rel_error),
            Measure::Lit => (self.lit.rms_rel_error, self.lit.max_rel_error),
        }
    }

    pub fn rms(&self, m: Measure) -> f64 {
        self.errors(m).0
    }
}

/// The result of one configuration's solve.
pub struct Measured {
    /// In shot order; `config` is 0 (the caller renumbers).
    pub checkpoints: Vec<Checkpoint>,
    /// The final solution, pushed and pulled.
    pub hierarchy: Hierarchy,
}

/// The reference as the summary reports it.
#[derive(Clone, Debug, Serialize)]
pub struct ReferenceInfo {
    pub settings: ReferenceSettings,
    /// The reference's own Monte Carlo error estimate (area-weighted RMS relative, over all
    /// patches as [`reference::compare`] measures).
    pub error_estimate: f64,
    pub stats: ReferenceStats,
    /// Seconds to compute or load it.
    pub time_s: f64,
}

/// Everything a sweep measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchSummary {
    pub device: String,
    pub scene: String,
    pub configs: Vec<Config>,
    /// All checkpoints, configuration by configuration, each in shot order.
    pub checkpoints: Vec<Checkpoint>,
    /// Indices into `checkpoints` of the Pareto front in (time, RMS error over all patches),
    /// by time.
    pub pareto: Vec<usize>,
    /// The same in (time, RMS error over lit patches).
    pub pareto_lit: Vec<usize>,
    pub reference: ReferenceInfo,
    /// Wall time of the sweep without the reference, seconds.
    pub sweep_s: f64,
    /// The files written.
    pub written: Vec<PathBuf>,
    /// `pareto.md`'s text.
    pub markdown: String,
}

impl BenchSummary {
    /// The last checkpoint of configuration `c`.
    pub fn last_of(&self, c: usize) -> Option<&Checkpoint> {
        self.checkpoints.iter().rev().find(|k| k.config == c)
    }

    /// The index of the configuration equal to `want`, if swept.
    pub fn find(&self, want: &Config) -> Option<usize> {
        self.configs.iter().position(|c| c == want)
    }

    /// The Pareto front under `m`.
    pub fn front(&self, m: Measure) -> &[usize] {
        match m {
            Measure::All => &self.pareto,
            Measure::Lit => &self.pareto_lit,
        }
    }
}

/// The solution's radiosity at a reference node (see the module doc). Every polygon must be
/// clean (call `push_pull_all` first).
fn solution_at(hierarchy: &Hierarchy, p: usize, node: NodeId) -> Rgb {
    hierarchy.radiosity(p, hierarchy.clamp_to_depth(p, node))
}

/// Error over all patches of a pushed-and-pulled hierarchy against `reference`, at the
/// reference's level ([`reference::compare`]).
pub fn solution_error(scene: &Scene, reference: &Reference, hierarchy: &Hierarchy) -> ErrorStats {
    debug_assert!(
        (0..hierarchy.polygon_count()).all(|p| !hierarchy.is_dirty(p)),
        "solution_error needs every polygon push-pulled"
    );
    reference::compare(scene, reference, |p, node| solution_at(hierarchy, p, node))
}

/// Error over the lit reference patches (radiosity at least [`LIT_FRACTION`] of the scene's
/// area-weighted mean, channels averaged), with the relative error of [`reference::compare`]:
/// `|B_sol - B_ref| / max(B_ref, floor)` per channel, averaged over channels, non-finite as
/// infinite. `floor` is the one `compare` reported.
pub fn lit_error(
    scene: &Scene,
    reference: &Reference,
    hierarchy: &Hierarchy,
    floor: f64,
) -> LitError {
    let level = reference.level;
    let count = 1u32 << (2 * level);
    let mean3 = |b: Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let (mut area, mut mean) = (0.0, 0.0);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let a = NodeId::from_position(level, pos).area(poly);
            area += a;
            mean += a * mean3(reference.radiosity[p][pos as usize]);
        }
    }
    let threshold = if area > 0.0 {
        LIT_FRACTION * mean / area
    } else {
        0.0
    };
    let (mut sq, mut lit_area, mut max) = (0.0, 0.0, 0.0f64);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let node = NodeId::from_position(level, pos);
            let r = reference.radiosity[p][pos as usize];
            if mean3(r) < threshold {
                continue;
            }
            let a = node.area(poly);
            let s = solution_at(hierarchy, p, node);
            let e = (0..3)
                .map(|k| (s[k] - r[k]).abs() / r[k].max(floor))
                .sum::<f64>()
                / 3.0;
            let e = if e.is_finite() { e } else { f64::INFINITY };
            sq += a * e * e;
            lit_area += a;
            max = max.max(e);
        }
    }
    LitError {
        rms_rel_error: if lit_area > 0.0 {
            (sq / lit_area).sqrt()
        } else {
            0.0
        },
        max_rel_error: max,
        dark_area_fraction: if area > 0.0 {
            1.0 - lit_area / area
        } else {
            0.0
        },
    }
}

/// Solves one configuration, measuring the error at each of `checkpoints` (ascending shot
/// counts; the last is the cap) and where the solve stops early (unshot at most `until`, or
/// nothing left to shoot).
pub fn measure(
    gpu: &Gpu,
    scene: &Scene,
    settings: &SolveSettings,
    reference: &Reference,
    checkpoints: &[usize],
    until: f64,
    warm_up: bool,
) -> Result<Measured> {
    let cap = checkpoints.last().copied().unwrap_or(1).max(1);
    let mut settings = settings.clone();
    settings.shots = Some(cap);
    settings.until = Some(until);
    settings.validate()?;
    let mut session = Session::new(gpu, scene, &settings)?;
    if warm_up {
        session.warm_up()?;
    }
    let solver = &mut session.solver;
    let mut out: Vec<Checkpoint> = Vec::new();
    let mut next = 0;
    loop {
        let stepped = solver.step()?.is_some();
        let shots = solver.history.len();
        while next < checkpoints.len() && checkpoints[next] < shots {
            next += 1;
        }
        let at_checkpoint = next < checkpoints.len() && checkpoints[next] == shots;
        let finished = !stepped || shots >= cap || solver.unshot_fraction() <= until;
        let recorded = out.last().is_some_and(|k| k.shots == shots);
        if (at_checkpoint || finished) && !recorded {
            let t = Instant::now();
            solver.hierarchy.push_pull_all();
            let finish_s = t.elapsed().as_secs_f64();
            let error = solution_error(scene, reference, &solver.hierarchy);
            let lit = lit_error(scene, reference, &solver.hierarchy, error.floor);
            out.push(Checkpoint {
                config: 0,
                shots,
                time_s: solver.times.total,
                unshot_fraction: solver.unshot_fraction(),
                error,
                lit,
                finish_s,
            });
        }
        if finished {
            break;
        }
    }
    solver.hierarchy.push_pull_all();
    session.check_validation()?;
    Ok(Measured {
        checkpoints: out,
        hierarchy: session.solver.hierarchy,
    })
}

/// Runs the sweep on `gpu` and writes the outputs; `progress(done, total)` after the reference
/// (`done = 0`) and after every configuration (`total` configurations).
pub fn run(
    gpu: &Gpu,
    scene: &Scene,
    settings: &BenchSettings,
    mut progress: impl FnMut(usize, usize),
) -> Result<BenchSummary> {
    settings.validate()?;
    let mut base = SolveSettings::for_scene(scene);
    if let Some(h) = &settings.hierarchy {
        base.hierarchy = h.clone();
    }
    for c in &settings.configs {
        c.settings(&base).validate()?;
    }
    std::fs::create_dir_all(&settings.out_dir).map_err(|source| Error::Io {
        path: settings.out_dir.clone(),
        source,
    })?;

    let t = Instant::now();
    let reference = reference::solve_cached(scene, &settings.reference, &settings.cache_dir)?;
    let reference_s = t.elapsed().as_secs_f64();
    let total = settings.configs.len();
    progress(0, total);

    let t = Instant::now();
    let mut checkpoints = Vec::new();
    for (i, c) in settings.configs.iter().enumerate() {
        let m = measure(
            gpu,
            scene,
            &c.settings(&base),
            &reference,
            &settings.checkpoints,
            settings.until,
            settings.warm_up,
        )?;
        checkpoints.extend(
            m.checkpoints
                .into_iter()
                .map(|k| Checkpoint { config: i, ..k }),
        );
        progress(i + 1, total);
    }
    let sweep_s = t.elapsed().as_secs_f64();

    let mut summary = BenchSummary {
        device: gpu.name.clone(),
        scene: scene.name.clone(),
        configs: settings.configs.clone(),
        pareto: pareto_front(&checkpoints, Measure::All),
        pareto_lit: pareto_front(&checkpoints, Measure::Lit),
        checkpoints,
        reference: ReferenceInfo {
            settings: reference.settings.clone(),
            error_estimate: reference.error_estimate,
            stats: reference.stats.clone(),
            time_s: reference_s,
        },
        sweep_s,
        written: Vec::new(),
        markdown: String::new(),
    };
    summary.markdown = markdown(&summary);
    let files: [(&str, Vec<u8>); 3] = [
        ("results.csv", csv(&summary).into_bytes()),
        ("pareto.md", summary.markdown.clone().into_bytes()),
        ("error_vs_time.svg", svg(&summary).into_bytes()),
    ];
    for (name, bytes) in files {
        let path = settings.out_dir.join(name);
        write_atomic(&path, &bytes)?;
        summary.written.push(path);
    }
    Ok(summary)
}

/// Indices of the checkpoints that no other checkpoint beats in both time and RMS error under
/// `m` (of equal ones the first), ordered by time.
pub fn pareto_front(points: &[Checkpoint], m: Measure) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].time_s.is_finite() && points[i].rms(m).is_finite())
        .collect();
    order.sort_by(|&a, &b| {
        points[a]
            .time_s
            .total_cmp(&points[b].time_s)
            .then(points[a].rms(m).total_cmp(&points[b].rms(m)))
    });
    let mut best = f64::INFINITY;
    let mut out = Vec::new();
    for i in order {
        let e = points[i].rms(m);
        if e < best {
            best = e;
            out.push(i);
        }
    }
    out
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The header of `results.csv`: the issue's columns first, then the extras.
pub const CSV_HEADER: &str = "variant,hemicube_res,lod_bias,acos,shots,time_s,rms_rel_error,\
max_rel_error,unshot_fraction,worst_object,worst_object_rel_error,lit_rms_rel_error,\
lit_max_rel_error,dark_area_fraction,hemicube_min_res,finish_s";

/// `results.csv`: one row per checkpoint.
pub fn csv(s: &BenchSummary) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for k in &s.checkpoints {
        let c = &s.configs[k.config];
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.variant.name(),
            c.max_res,
            c.lod_bias,
            acos_name(c.acos),
            k.shots,
            k.time_s,
            k.error.rms_rel_error,
            k.error.max_rel_error,
            k.unshot_fraction,
            csv_field(&k.error.worst_object.0),
            k.error.worst_object.1,
            k.lit.rms_rel_error,
            k.lit.max_rel_error,
            k.lit.dark_area_fraction,
            c.min_res,
            k.finish_s
        );
    }
    out
}

/// A relative error as a percentage with three significant digits.
fn pct(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let p = 100.0 * x;
    if p >= 100.0 {
        format!("{p:.0} %")
    } else if p >= 10.0 {
        format!("{p:.1} %")
    } else {
        format!("{p:.2} %")
    }
}

fn ratio(a: f64, b: f64) -> String {
    if b > 0.0 && a.is_finite() && b.is_finite() {
        format!("{:.2}", a / b)
    } else {
        "-".into()
    }
}

/// The one-line description of the reference.
pub fn reference_line(s: &BenchSummary) -> String {
    let r = &s.reference;
    format!(
        "reference: level {} ({} patches), {} rays per occludable pair, residual {:.1e}, {:.1} s; \
         own error estimate {} RMS (Monte Carlo visibility, over all patches; point quadrature \
         not included)",
        r.settings.level,
        r.stats.patches,
        r.stats.rays_per_pair,
        r.stats.residual_ratio,
        r.time_s,
        pct(r.error_estimate),
    )
}

/// The dark area the lit measure leaves out (the same at every checkpoint).
fn dark_area(s: &BenchSummary) -> f64 {
    s.checkpoints
        .first()
        .map_or(0.0, |k| k.lit.dark_area_fraction)
}

/// The Pareto table under `m` (Markdown).
pub fn pareto_table(s: &BenchSummary, m: Measure) -> String {
    let mut out = String::from(
        "| variant | R | min R | LOD bias | acos | shots | time s | RMS rel. error | \
         max rel. error | unshot |\n\
         | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for &i in s.front(m) {
        let k = &s.checkpoints[i];
        let c = &s.configs[k.config];
        let (rms, max) = k.errors(m);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {:.4} | {} | {} | {:.1e} |",
            c.variant.name(),
            c.max_res,
            c.min_res,
            c.lod_bias,
            acos_name(c.acos),
            k.shots,
            k.time_s,
            pct(rms),
            pct(max),
            k.unshot_fraction
        );
    }
    out
}

/// Distinct values in first-seen order.
fn distinct<T: PartialEq + Copy>(it: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = Vec::new();
    for x in it {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The comparisons the paper's claims need, at the final checkpoint of each configuration
/// (every configuration runs to the same stop), under `m`.
pub fn comparisons(s: &BenchSummary, m: Measure) -> String {
    let mut out = String::new();
    let last = |c: &Config| s.find(c).and_then(|i| s.last_of(i));
    let cell = |c: &Config| match last(c) {
        Some(k) => format!("{} ({:.2} s, {})", pct(k.rms(m)), k.time_s, k.shots),
        None => "-".into(),
    };
    let res = distinct(s.configs.iter().map(|c| c.max_res));
    let bias = distinct(s.configs.iter().map(|c| c.lod_bias));
    let variants = distinct(s.configs.iter().map(|c| c.variant));
    let exact = |v, r, b| Config::new(v, r, b, AcosMode::Exact);

    let _ = writeln!(
        out,
        "### Variants at equal resolution and bias: final RMS / max error over {} (exact angles)\n",
        m.title()
    );
    out.push_str("| R | LOD bias |");
    for v in &variants {
        let _ = write!(out, " {} |", v.name());
    }
    out.push_str(" hybrid-clamp / hemicube, RMS | max |\n| ---: | ---: |");
    for _ in &variants {
        out.push_str(" ---: |");
    }
    out.push_str(" ---: | ---: |\n");
    for &r in &res {
        for &b in &bias {
            let _ = write!(out, "| {r} | {b} |");
            for &v in &variants {
                let cell = last(&exact(v, r, b)).map_or("-".into(), |k| {
                    let (rms, max) = k.errors(m);
                    format!("{} / {}", pct(rms), pct(max))
                });
                let _ = write!(out, " {cell} |");
            }
            let hc = last(&exact(Variant::HybridClamp, r, b)).map(|k| k.errors(m));
            let h = last(&exact(Variant::Hemicube, r, b)).map(|k| k.errors(m));
            let (q_rms, q_max) = match (hc, h) {
                (Some(a), Some(b)) => (ratio(a.0, b.0), ratio(a.1, b.1)),
                _ => ("-".into(), "-".into()),
            };
            let _ = writeln!(out, " {q_rms} | {q_max} |");
        }
    }

    let _ = write!(
        out,
        "\n### LOD bias: final RMS error over {} (solve time s, shots; exact angles)\n\n\
         | variant | R |",
        m.title()
    );
    for b in &bias {
        let _ = write!(out, " bias {b} |");
    }
    out.push_str("\n| --- | ---: |");
    for _ in &bias {
        out.push_str(" ---: |");
    }
    out.push('\n');
    for &v in &variants {
        for &r in &res {
            let _ = write!(out, "| {} | {r} |", v.name());
            for &b in &bias {
                let _ = write!(out, " {} |", cell(&exact(v, r, b)));
            }
            out.push('\n');
        }
    }

    let tables: Vec<&Config> = s
        .configs
        .iter()
        .filter(|c| c.acos == AcosMode::Table)
        .collect();
    if !tables.is_empty() {
        let _ = write!(
            out,
            "\n### The acos table's cost: final errors over {}, table against exact\n\n\
             | variant | R | LOD bias | RMS exact | RMS table | ratio | max exact | max table |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
            m.title()
        );
        for t in tables {
            let e = Config {
                acos: AcosMode::Exact,
                ..*t
            };
            if let (Some(kt), Some(ke)) = (last(t), last(&e)) {
                let ((rt, mt), (re, me)) = (kt.errors(m), ke.errors(m));
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    t.variant.name(),
                    t.max_res,
                    t.lod_bias,
                    pct(re),
                    pct(rt),
                    ratio(rt, re),
                    pct(me),
                    pct(mt)
                );
            }
        }
    }
    out
}

/// `pareto.md`.
pub fn markdown(s: &BenchSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Error against time: {}\n", s.scene);
    let _ = writeln!(
        out,
        "Device: {}. {} configurations, {} checkpoints, sweep {:.1} s (reference not included).\n",
        s.device,
        s.configs.len(),
        s.checkpoints.len(),
        s.sweep_s
    );
    let _ = writeln!(out, "{}.\n", reference_line(s));
    let min_all = s
        .checkpoints
        .iter()
        .map(|k| k.rms(Measure::All))
        .fold(f64::INFINITY, f64::min);
    let min_lit = s
        .checkpoints
        .iter()
        .map(|k| k.rms(Measure::Lit))
        .fold(f64::INFINITY, f64::min);
    if min_all.is_finite() && s.reference.error_estimate > 0.0 {
        let _ = writeln!(
            out,
            "The smallest RMS errors measured, {} over all patches and {} over the lit ones, \
             are {:.0} and {:.0} times the reference's own estimate.\n",
            pct(min_all),
            pct(min_lit),
            min_all / s.reference.error_estimate,
            min_lit / s.reference.error_estimate
        );
    }
    let _ = writeln!(
        out,
        "Time is the solver's cumulative time (shooter choice and its push-pull, hemicube render \
         and readback, decode, update); each checkpoint's push-pull of every polygon is excluded \
         (it is `finish_s` in results.csv). Errors are relative, channels averaged, area-weighted \
         over the reference's patches: *all* patches as `reference::compare` measures, and the \
         *lit* ones, whose reference radiosity is at least {} of the scene's mean ({} of the \
         area is dark and left out there). Over all patches, patches the reference leaves dark \
         while the solution's patch mean is lit count relative errors up to 1e6 and can dominate \
         (in the Cornell box: floor patches whose centre lies under a block, the ceiling behind \
         the light), because the reference takes a patch's value at its centre.\n",
        pct(LIT_FRACTION),
        pct(dark_area(s))
    );
    for m in Measure::BOTH {
        let _ = writeln!(
            out,
            "## Pareto front (time, RMS error over {})\n",
            m.title()
        );
        out.push_str(&pareto_table(s, m));
        out.push('\n');
    }
    for m in Measure::BOTH {
        let _ = writeln!(out, "## Comparisons over {}\n", m.title());
        out.push_str(&comparisons(s, m));
        out.push('\n');
    }
    out
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn variant_colour(v: Variant) -> &'static str {
    match v {
        Variant::Hemicube => "#d62728",
        Variant::Analytic => "#ff7f0e",
        Variant::Hybrid => "#2ca02c",
        Variant::HybridClamp => "#1f77b4",
    }
}

/// Decade range `[lo, hi]` (exponents) covering the positive finite `values`, at least one
/// decade wide.
fn decades(values: impl Iterator<Item = f64>) -> (i32, i32) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0, 1);
    }
    let (a, mut b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    if b <= a {
        b = a + 1;
    }
    (a, b)
}

/// The configuration of each variant with the lowest final RMS error under `m`.
fn best_per_variant(s: &BenchSummary, m: Measure) -> Vec<(Variant, Option<usize>)> {
    distinct(s.configs.iter().map(|c| c.variant))
        .into_iter()
        .map(|v| {
            let b = (0..s.configs.len())
                .filter(|&c| s.configs[c].variant == v)
                .filter_map(|c| s.last_of(c).map(|k| (c, k.rms(m))))
                .filter(|(_, e)| e.is_finite())
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(c, _)| c);
            (v, b)
        })
        .collect()
}

/// One log-log panel at `(x_off, y_off)` of size `(pw, ph)`: axes with decade ticks, a faint
/// line per configuration, the best of each variant bold, the Pareto front dotted, the
/// reference's own error estimate dashed grey.
fn panel(o: &mut String, s: &BenchSummary, m: Measure, x_off: f64, y_off: f64, pw: f64, ph: f64) {
    let ok = |k: &&Checkpoint| {
        k.time_s > 0.0 && k.rms(m) > 0.0 && k.time_s.is_finite() && k.rms(m).is_finite()
    };
    let (x0, x1) = decades(s.checkpoints.iter().filter(ok).map(|k| k.time_s));
    let est = s.reference.error_estimate;
    let (y0, y1) = decades(
        s.checkpoints
            .iter()
            .filter(ok)
            .map(|k| k.rms(m))
            .chain((est > 0.0).then_some(est)),
    );
    let px = |t: f64| x_off + (t.log10() - f64::from(x0)) / f64::from(x1 - x0) * pw;
    let py = |e: f64| y_off + ph - (e.log10() - f64::from(y0)) / f64::from(y1 - y0) * ph;
    let (right, bottom) = (x_off + pw, y_off + ph);

    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="13">{}</text>"#,
        x_off + pw / 2.0,
        y_off - 8.0,
        m.title()
    );
    for (lo, hi, vertical_axis) in [(x0, x1, false), (y0, y1, true)] {
        for d in lo..=hi {
            for k in 1..10 {
                if d == hi && k > 1 {
                    break;
                }
                let v = f64::from(k) * 10f64.powi(d);
                let major = k == 1;
                let (grid, len) = if major {
                    ("#cccccc", 6.0)
                } else {
                    ("#eeeeee", 3.0)
                };
                if vertical_axis {
                    let y = py(v);
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x_off:.1}" y1="{y:.2}" x2="{right:.1}" y2="{y:.2}" stroke="{grid}"/>"#
                    );
                    let _ = writeln!(
                        o,
                        r#"<line x1="{:.1}" y1="{y:.2}" x2="{x_off:.1}" y2="{y:.2}" stroke="black"/>"#,
                        x_off - len
                    );
                    if major {
                        let _ = writeln!(
                            o,
                            r#"<text x="{:.1}" y="{:.2}" text-anchor="end">10<tspan dy="-5" font-size="9">{d}</tspan></text>"#,
                            x_off - 9.0,
                            y + 4.0
                        );
                    }
                } else {
                    let x = px(v);
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x:.2}" y1="{y_off:.1}" x2="{x:.2}" y2="{bottom:.1}" stroke="{grid}"/>"#
                    );
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x:.2}" y1="{bottom:.1}" x2="{x:.2}" y2="{:.1}" stroke="black"/>"#,
                        bottom + len
                    );
                    if major {
                        let _ = writeln!(
                            o,
                            r#"<text x="{x:.2}" y="{:.1}" text-anchor="middle">10<tspan dy="-5" font-size="9">{d}</tspan></text>"#,
                            bottom + 22.0
                        );
                    }
                }
            }
        }
    }
    let _ = writeln!(
        o,
        r#"<rect x="{x_off:.1}" y="{y_off:.1}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="black"/>"#
    );
    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">solve time, s (cumulative; checkpoints excluded)</text>"#,
        x_off + pw / 2.0,
        bottom + 42.0
    );
    let (lx, ly) = (x_off - 52.0, y_off + ph / 2.0);
    let _ = writeln!(
        o,
        r#"<text x="{lx:.1}" y="{ly:.1}" text-anchor="middle" transform="rotate(-90 {lx:.1} {ly:.1})">RMS relative error</text>"#
    );

    let best = best_per_variant(s, m);
    let _ = writeln!(o, r#"<g fill="none">"#);
    for (c, cfg) in s.configs.iter().enumerate() {
        let pts: Vec<String> = s
            .checkpoints
            .iter()
            .filter(|k| k.config == c)
            .filter(ok)
            .map(|k| format!("{:.2},{:.2}", px(k.time_s), py(k.rms(m))))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let bold = best.iter().any(|(_, b)| *b == Some(c));
        let dash = if cfg.acos == AcosMode::Table {
            r#" stroke-dasharray="5 3""#
        } else {
            ""
        };
        let (width, opacity) = if bold { (2.5, 1.0) } else { (1.0, 0.3) };
        let _ = writeln!(
            o,
            r#"<polyline points="{}" stroke="{}" stroke-width="{width}" stroke-opacity="{opacity}"{dash}><title>{}</title></polyline>"#,
            pts.join(" "),
            variant_colour(cfg.variant),
            xml_escape(&cfg.label())
        );
    }
    let front: Vec<String> = s
        .front(m)
        .iter()
        .map(|&i| &s.checkpoints[i])
        .filter(ok)
        .map(|k| format!("{:.2},{:.2}", px(k.time_s), py(k.rms(m))))
        .collect();
    if !front.is_empty() {
        let _ = writeln!(
            o,
            r#"<polyline points="{}" stroke="black" stroke-width="1.2" stroke-dasharray="1 3"/>"#,
            front.join(" ")
        );
    }
    let _ = writeln!(o, "</g>");
    for &(v, b) in &best {
        let Some(c) = b else { continue };
        for k in s.checkpoints.iter().filter(|k| k.config == c).filter(ok) {
            let _ = writeln!(
                o,
                r#"<circle cx="{:.2}" cy="{:.2}" r="2.5" fill="{}"/>"#,
                px(k.time_s),
                py(k.rms(m)),
                variant_colour(v)
            );
        }
    }
    if est > 0.0 {
        let y = py(est);
        let _ = writeln!(
            o,
            r##"<line x1="{x_off:.1}" y1="{y:.2}" x2="{right:.1}" y2="{y:.2}" stroke="#777777" stroke-dasharray="6 4"/>"##
        );
        let _ = writeln!(
            o,
            r##"<text x="{:.1}" y="{:.2}" text-anchor="end" fill="#555555" font-size="11">reference's own error estimate</text>"##,
            right - 4.0,
            y - 4.0
        );
    }
}

/// `error_vs_time.svg`: RMS error against time, log-log, a panel per [`Measure`]. Every
/// configuration is a faint line in its variant's colour (dashed with the acos table); the
/// configuration of each variant with the lowest final error is bold with markers; the Pareto
/// front is a black dotted line; the reference's own error estimate a grey dashed line.
pub fn svg(s: &BenchSummary) -> String {
    let (pw, ph) = (470.0, 400.0);
    let (left, gap, top, bottom, legend) = (80.0, 90.0, 64.0, 70.0, 250.0);
    let w = left + 2.0 * pw + gap + legend;
    let h = top + ph + bottom;
    let mut o = String::new();
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        o,
        r#"<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>"#
    );
    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="24" text-anchor="middle" font-size="15">{}: RMS relative error against solve time ({})</text>"#,
        left + pw + gap / 2.0,
        xml_escape(&s.scene),
        xml_escape(&s.device)
    );
    for (i, m) in Measure::BOTH.into_iter().enumerate() {
        panel(&mut o, s, m, left + i as f64 * (pw + gap), top, pw, ph);
    }

    // Legend; "best" names the lit panel's choice.
    let lx = left + 2.0 * pw + gap + 24.0;
    let mut ly = top + 10.0;
    for (v, b) in best_per_variant(s, Measure::Lit) {
        let _ = writeln!(
            o,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="2.5"/>"#,
            lx + 26.0,
            variant_colour(v)
        );
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            lx + 32.0,
            ly + 4.0,
            v.name()
        );
        if let Some(c) = b {
            let cfg = &s.configs[c];
            let _ = writeln!(
                o,
                r##"<text x="{:.1}" y="{:.1}" font-size="10" fill="#555555">bold (lit): R {}, bias {}{}</text>"##,
                lx + 32.0,
                ly + 17.0,
                cfg.max_res,
                cfg.lod_bias,
                if cfg.acos == AcosMode::Table {
                    ", table"
                } else {
                    ""
                }
            );
        }
        ly += 36.0;
    }
    let notes = [
        (
            r##"stroke="#888888" stroke-opacity="0.5""##,
            "faint: other R and LOD bias",
        ),
        (
            r##"stroke="#888888" stroke-dasharray="5 3""##,
            "dashed: acos table",
        ),
        (
            r#"stroke="black" stroke-dasharray="1 3""#,
            "dotted: Pareto front",
        ),
        (
            r##"stroke="#777777" stroke-dasharray="6 4""##,
            "reference's error estimate",
        ),
    ];
    for (style, text) in notes {
        let _ = writeln!(
            o,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" {style} stroke-width="1.5"/>"#,
            lx + 26.0
        );
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{:.1}" font-size="11">{text}</text>"#,
            lx + 32.0,
            ly + 4.0
        );
        ly += 20.0;
    }
    let _ = writeln!(
        o,
        r##"<text x="{lx:.1}" y="{:.1}" font-size="10" fill="#555555">lit: reference at least {} of the mean</text>"##,
        ly + 8.0,
        pct(LIT_FRACTION)
    );
    o.push_str("</svg>\n");
    o
}
