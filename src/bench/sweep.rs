//! What to sweep, one configuration's solve with its checkpoints, and the whole sweep.

use super::{
    csv, lit_error, markdown, pareto_front, solution_error, svg, BenchSummary, Checkpoint, Measure,
    Measured, ReferenceInfo,
};
use crate::error::{Error, Result, Setting};
use crate::output::write_atomic;
use crate::radiosity::decode::Variant;
use crate::radiosity::formfactor::AcosMode;
use crate::radiosity::hierarchy::HierarchySettings;
use crate::radiosity::solver::SolveSettings;
use crate::reference::{self, Reference, ReferenceSettings};
use crate::scene::Scene;
use crate::session::Session;
use crate::vk::Gpu;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Paths per patch of the default (path-traced) reference: about 1.5 % RMS of noise per lit
/// patch on the Cornell box, under a minute at level 4 there.
pub const REFERENCE_PATHS: u32 = 16_384;
/// The same for `--quick`.
pub const QUICK_REFERENCE_PATHS: u32 = 4096;
/// The default reference's noise target over the lit patches (not for `--quick`): more paths
/// where `REFERENCE_PATHS` leave more (the Cornell box: about 4.5 times as many).
pub const REFERENCE_NOISE: f64 = 0.005;

/// The default reference keeps at most this many patches (form factors cost `patches^2`).
pub const REFERENCE_PATCH_BUDGET: usize = 4096;

/// The refinement levels the sweep tries (`--refine-links`).
pub const SWEEP_REFINE_LINKS: u8 = 3;

/// The finer hemicube resolutions the full sweep solves the default settings at (each with
/// `--hemicube-min` a quarter of it).
pub const FINE_RES: [u32; 2] = [512, 1024];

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
    /// The paper's shooters and links: no near shooters, shots from node centres with the
    /// node's mean, links where the mip selection puts them (`--near-shooter 0 --centre-shots
    /// --near-receiver 0`); false keeps the solver's error control.
    pub paper_shooters: bool,
    /// Links refined where their factor varies, at most this many levels (`--refine-links`;
    /// 0: off, the solver's default).
    pub refine_links: u8,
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
            paper_shooters: false,
            refine_links: 0,
        }
    }

    /// The same point with the paper's shooters.
    pub fn with_paper_shooters(self) -> Config {
        Config {
            paper_shooters: true,
            ..self
        }
    }

    /// The same point with links refined down to `levels` levels.
    pub fn with_refine_links(self, levels: u8) -> Config {
        Config {
            refine_links: levels,
            ..self
        }
    }

    /// The solver's defaults as a sweep point.
    pub fn defaults() -> Config {
        Config::new(
            Variant::HybridClamp,
            SolveSettings::DEFAULT_MAX_RES,
            SolveSettings::DEFAULT_LOD_BIAS,
            AcosMode::Exact,
        )
    }

    /// `hybrid-clamp R256 bias 1.5 table paper shooters refined 3`.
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
        ) + if self.paper_shooters {
            " paper shooters"
        } else {
            ""
        } + &if self.refine_links > 0 {
            format!(" refined {}", self.refine_links)
        } else {
            String::new()
        }
    }

    /// `base` with this configuration's settings.
    pub fn settings(&self, base: &SolveSettings) -> SolveSettings {
        let mut s = base.clone();
        s.variant = self.variant;
        s.max_res = self.max_res;
        s.min_res = self.min_res;
        s.lod_bias = self.lod_bias;
        s.acos = self.acos;
        s.refine_links = self.refine_links;
        if self.paper_shooters {
            s.hierarchy.near_fraction = 0.0;
            s.power_centroid = false;
            s.near_receiver = 0.0;
            s.refine_strong = 0;
        }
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
    /// averaged over 2^(5 - level) squared points (at most 8 x 8) and their corners: on the
    /// Cornell box level 4 with 2 x 2 points.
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
            // Path-traced: the patch solve's error estimate leaves out its shooters'
            // discretisation, measured at 5 % lit RMS on the Cornell box against this one.
            paths: if quick {
                QUICK_REFERENCE_PATHS
            } else {
                REFERENCE_PATHS
            },
            noise: if quick { 0.0 } else { REFERENCE_NOISE },
            ..ReferenceSettings::default()
        }
    }

    /// Every variant at every resolution (64, 128, 256; quick: 64, 128) and LOD bias (0, 0.5,
    /// 1.5, 2.5; quick: 0.5, 1.5) with exact angles, plus hybrid-clamp with the acos table at
    /// R = 128 and every bias (the table at one resolution only, to bound the sweep), plus
    /// hybrid-clamp at the default bias and every resolution with the paper's shooters, and
    /// with links refined; the full sweep also the defaults at `FINE_RES`.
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
        // At the default variant and bias and every resolution: the solver's error control
        // against the paper's shooters, then links refined where their factor varies.
        let default_at = |r: u32| {
            Config::new(
                Variant::HybridClamp,
                r,
                SolveSettings::DEFAULT_LOD_BIAS,
                AcosMode::Exact,
            )
        };
        out.extend(res.iter().map(|&r| default_at(r).with_paper_shooters()));
        out.extend(
            res.iter()
                .map(|&r| default_at(r).with_refine_links(SWEEP_REFINE_LINKS)),
        );
        // The knob the error budget found to lead once the stop is the per-leaf one: the
        // default settings at finer hemicubes (the full sweep only; R 1024 is most of its time).
        if !quick {
            out.extend(FINE_RES.iter().map(|&r| default_at(r)));
        }
        out
    }

    /// The shot cap: the last checkpoint.
    pub fn max_shots(&self) -> usize {
        self.checkpoints.last().copied().unwrap_or(1)
    }

    fn validate(&self) -> Result<()> {
        if self.configs.is_empty() {
            return Err(Error::setting(
                Setting::BenchSweep,
                "the sweep has no configurations",
            ));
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

/// Fails with [`Error::Validation`], naming the configuration, when the validation layer
/// reported anything since the last check.
fn validation_error(gpu: &Gpu, during: &str) -> Result<()> {
    crate::session::check_validation(gpu).map_err(|e| match e {
        Error::Validation { count, first } => Error::Validation {
            count,
            first: format!("{first} (during {during})"),
        },
        other => other,
    })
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
    // Each configuration gets a fresh session; before its first shot one hemicube is rendered
    // and discarded (see [`crate::bench`]).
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
        // The solver's own stop: `until` (counted per leaf, as for every solve), or the cap.
        let finished = !stepped || solver.done();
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
    Ok(Measured {
        checkpoints: out,
        hierarchy: session.into_solver().hierarchy,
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
        validation_error(gpu, &c.label())?;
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
            own_error: reference.own_error,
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
        ("error_vs_time.svg", svg(&summary)?.into_bytes()),
    ];
    for (name, bytes) in files {
        let path = settings.out_dir.join(name);
        write_atomic(&path, &bytes)?;
        summary.written.push(path);
    }
    Ok(summary)
}
