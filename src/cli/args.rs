//! The options several subcommands share, and their mapping onto the library's settings. The
//! library owns every default ([`SolveSettings::for_scene`] and its constants): an option the
//! user did not give leaves the library's value alone, and the help texts print the library's
//! constants. Setting errors come back typed ([`miprad::Setting`]) and are named by their flag
//! in [`super::flag`].

use anyhow::Result;
use clap::{Args, ValueEnum};
use glam::DVec3;
use indicatif::{ProgressBar, ProgressStyle};
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::AcosMode;
use miprad::radiosity::hierarchy::HierarchySettings;
use miprad::radiosity::report::Report;
use miprad::radiosity::solver::{Acceleration, ShotRecord, SolveSettings};
use miprad::render::RenderSettings;
use miprad::scene::{Camera, Scene};
use miprad::vk::GpuDesc;
use std::io::IsTerminal;
use std::path::Path;

#[derive(Args, Clone)]
pub(crate) struct DeviceArgs {
    /// Enable the Vulkan validation layer; any warning or error fails the run.
    #[arg(long)]
    pub validate: bool,
    /// Use the first device whose name contains this (also: env MIPRAD_DEVICE).
    #[arg(long)]
    pub device: Option<String>,
}

impl DeviceArgs {
    pub(crate) fn desc(&self) -> GpuDesc {
        GpuDesc {
            validate: self.validate,
            device_name: self.device.clone(),
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum FfArg {
    Hemicube,
    Analytic,
    Hybrid,
    HybridClamp,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum AccelArg {
    Auto,
    Plain,
    Overshoot,
    Relax,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum AcosArg {
    Exact,
    Table,
}

#[derive(Args, Clone)]
pub(crate) struct SolveArgs {
    /// Stop after N shots.
    #[arg(long)]
    pub shots: Option<usize>,
    /// Stop when the unshot power (magnitudes per leaf, so an overshoot's debts count) falls to
    /// F times the emitted power.
    #[arg(long)]
    pub until: Option<f64>,
    #[arg(long, help = format!(
        "Stop when the estimated error (unshot power amplified by the measured return fraction, over the total power) is at most F in every channel [default with no stop given: {}; at most {} shots]",
        SolveSettings::DEFAULT_TOLERANCE, SolveSettings::DEFAULT_SHOT_CAP))]
    pub tolerance: Option<f64>,
    /// Form-factor variant [default: hybrid-clamp].
    #[arg(long, value_enum)]
    pub ff: Option<FfArg>,
    #[arg(long, help = format!(
        "Largest hemicube resolution R (top face R x R); each shot picks R from its power [default: {}]",
        SolveSettings::DEFAULT_MAX_RES))]
    pub hemicube: Option<u32>,
    #[arg(long, help = format!(
        "Smallest hemicube resolution, at most --hemicube [default: {}, or --hemicube if that is smaller]; a stiff scene (return fraction above 0.5) lowers it by sqrt((1 - mu) / 0.5), to no less than 32",
        SolveSettings::DEFAULT_MIN_RES))]
    pub hemicube_min: Option<u32>,
    #[arg(long, allow_negative_numbers = true, help = format!(
        "Mip LOD bias: positive links coarser nodes (0.5 makes nearest-mip a floor: texels of 1-2 pixels) [default: {}]",
        SolveSettings::DEFAULT_LOD_BIAS))]
    pub lod_bias: Option<f32>,
    #[arg(long, value_name = "K", help = format!(
        "Near receivers finer: a hemicube pixel links a node no larger than K times its distance to the shooter, finer than the mip selection where that is coarser (0: off, the paper's links) [default: {}]",
        SolveSettings::DEFAULT_NEAR_RECEIVER))]
    pub near_receiver: Option<f32>,
    #[arg(long, help = format!(
        "Deepest quadtree level of any polygon (at most 12) [default: {}]",
        HierarchySettings::DEFAULT_MAX_LEVEL))]
    pub max_level: Option<u8>,
    #[arg(long, help = format!(
        "Target leaf size in scene units [default: scene diagonal / {}]",
        HierarchySettings::PATCHES_PER_DIAGONAL))]
    pub patch_size: Option<f64>,
    #[arg(long, help = format!(
        "Smallest shooter size in scene units [default: scene diagonal / {}]",
        HierarchySettings::SHOOTERS_PER_DIAGONAL))]
    pub shooter_size: Option<f64>,
    #[arg(long, value_name = "F", help = format!(
        "Strong shooters finer: below --shooter-size, down to a quarter of it, while a node carries at least F of the scene's unshot power (0: off, the paper's shooters) [default: {}]",
        HierarchySettings::DEFAULT_STRONG_FRACTION))]
    pub strong_shooter: Option<f64>,
    #[arg(long, value_name = "F", help = format!(
        "Near shooters finer: below --shooter-size, down to half of it, past a node whose centre lies within F of its sizes of another polygon in front of it (contact lines, corners; 0: off, the paper's shooters) [default: {}]",
        HierarchySettings::DEFAULT_NEAR_FRACTION))]
    pub near_shooter: Option<f64>,
    #[arg(long, help = format!(
        "Cut quads longer than A times their width into near-square pieces (0: keep every polygon whole) [default: {}]",
        HierarchySettings::DEFAULT_MAX_ASPECT))]
    pub max_aspect: Option<f64>,
    /// Edge angles in the form factor: exact (atan2) or the paper's 2048-entry table [default: exact].
    #[arg(long, value_enum)]
    pub acos: Option<AcosArg>,
    /// Acceleration: auto (over-relaxation where the measured return fraction says the scene is stiff, overshooting elsewhere), plain shooting, overshoot or relax [default: auto].
    #[arg(long, value_enum)]
    pub accel: Option<AccelArg>,
    /// The same as --accel overshoot.
    #[arg(long)]
    pub overshoot: bool,
    /// The same as --accel relax.
    #[arg(long)]
    pub relax: bool,
    /// No energy closure: each shot's form factors as computed, losing what no pixel links, and no link for nodes between pixel centres (the paper's method).
    #[arg(long)]
    pub no_closure: bool,
    /// Shoot from each node's centre with its mean radiosity (the paper's method) instead of from the centroid of its unshot power, which keeps a partly hidden node (under a block, around a lamp just below it) from shooting out of the pocket, with its links weighted by where that power lies (a block's foot gets the lit floor beside it, not the floor's mean with the part under the block; a node dimmer at one end sends less that way).
    #[arg(long)]
    pub centre_shots: bool,
    /// Receive an unoccluded link at finer nodes where its analytic form factor varies by more than a tenth across the node, each valued at its own centre, at most K levels below where the mip selection put it (removes the steps a coarse link leaves on a face lit at a grazing angle; 0: off, the paper's links) [default: 0].
    #[arg(long, value_name = "K")]
    pub refine_links: Option<u8>,
    /// As --refine-links, for the strong shots only (those at the largest hemicube and those with at least 1/64 of the first shot's power: the direct light and the first bounces), at least K levels (0: off, the paper's links) [default: 2].
    #[arg(long, value_name = "K")]
    pub refine_strong: Option<u8>,
    /// Shoot each piece of a polygon cut by --max-aspect by itself (the paper's shooters) instead of shooting the pieces together from the polygon as loaded wherever that polygon is smaller than twice the shooter size and its pieces have been picked at their roots.
    #[arg(long)]
    pub piece_shooters: bool,
    /// Draw up to N shots together: the greedy shooters of one state on different polygons, at the first's hemicube resolution and with at least half its power, each into its own tile of one attachment in one submission, then taken in turn, each sending what its node holds by then (1: each shot chosen after the one before it, the paper's method; on lavapipe batches are no faster, docs/results.md) [default: 1].
    #[arg(long, value_name = "N")]
    pub batch: Option<usize>,
    /// Do not draw ahead: draw each batch (--batch, one shot or more) when the one before it is taken (the paper's order), instead of choosing and submitting the next once a batch of weak shots is drawn, so that the hemicube draws while the CPU decodes and delivers (the next shooters chosen before that batch delivers, passing over its polygons, each sending what its node holds when taken).
    #[arg(long)]
    pub no_draw_ahead: bool,
    /// Run everything, leaving nothing out (for comparison with the default).
    #[arg(long)]
    pub no_leave_out: bool,
    /// Timing floor: the same pass with a trivial ID-only fragment shader (results meaningless).
    #[arg(long)]
    pub floor_shader: bool,
    /// Shade every rasterised fragment in one pass instead of a depth pre-pass then the visible ones (same pixels; for comparison).
    #[arg(long)]
    pub no_depth_prepass: bool,
    /// Write the JSON report here.
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
    /// Write the solve's timeline here as Chrome trace-event JSON (Perfetto, chrome://tracing): CPU stages and GPU timestamps per shot.
    #[arg(long, value_name = "FILE.json")]
    pub trace: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl SolveArgs {
    /// The library's settings for `scene` with what the user gave on top. Not yet checked:
    /// [`SolveSettings::validate`] refuses out-of-range and contradictory values.
    pub(crate) fn settings(&self, scene: &Scene) -> Result<SolveSettings> {
        let mut s = SolveSettings::for_scene(scene);
        s.shots = self.shots;
        s.until = self.until;
        s.tolerance = self.tolerance;
        s.floor_shader = self.floor_shader;
        s.closure = !self.no_closure;
        s.power_centroid = !self.centre_shots;
        if let Some(k) = self.refine_links {
            s.refine_links = k;
        }
        if let Some(k) = self.refine_strong {
            s.refine_strong = k;
        }
        s.depth_prepass = !self.no_depth_prepass;
        s.whole_cuts = !self.piece_shooters;
        if let Some(n) = self.batch {
            s.batch = n;
        }
        s.draw_ahead = !self.no_draw_ahead;
        let accel = [
            self.accel.map(|a| match a {
                AccelArg::Auto => Acceleration::Auto,
                AccelArg::Plain => Acceleration::Plain,
                AccelArg::Overshoot => Acceleration::Overshoot,
                AccelArg::Relax => Acceleration::Relax,
            }),
            self.overshoot.then_some(Acceleration::Overshoot),
            self.relax.then_some(Acceleration::Relax),
        ];
        let mut given = accel.iter().flatten();
        if let Some(&a) = given.next() {
            if let Some(&b) = given.find(|&&b| b != a) {
                return Err(miprad::Error::setting(
                    miprad::Setting::Acceleration,
                    format!("{} and {} contradict each other", a.name(), b.name()),
                )
                .into());
            }
            s.accel = a;
        }
        s.hierarchy.leave_out = !self.no_leave_out;
        if let Some(ff) = self.ff {
            s.variant = match ff {
                FfArg::Hemicube => Variant::Hemicube,
                FfArg::Analytic => Variant::Analytic,
                FfArg::Hybrid => Variant::Hybrid,
                FfArg::HybridClamp => Variant::HybridClamp,
            };
        }
        if let Some(r) = self.hemicube {
            s.max_res = r;
        }
        // A smallest resolution the user gave is checked against the largest as given; the
        // default follows a largest resolution set below it.
        s.min_res = self.hemicube_min.unwrap_or(s.min_res.min(s.max_res));
        if let Some(b) = self.lod_bias {
            s.lod_bias = b;
        }
        if let Some(k) = self.near_receiver {
            s.near_receiver = k;
        }
        if let Some(a) = self.acos {
            s.acos = match a {
                AcosArg::Exact => AcosMode::Exact,
                AcosArg::Table => AcosMode::Table,
            };
        }
        let h = &mut s.hierarchy;
        if let Some(l) = self.max_level {
            h.max_level = l;
        }
        if let Some(p) = self.patch_size {
            h.patch_size = p;
        }
        if let Some(p) = self.shooter_size {
            h.shooter_size = p;
        }
        if let Some(f) = self.strong_shooter {
            h.strong_fraction = f;
        }
        if let Some(f) = self.near_shooter {
            h.near_fraction = f;
        }
        if let Some(a) = self.max_aspect {
            h.max_aspect = a;
        }
        Ok(s)
    }

    /// Loads the scene, builds and checks the settings, and cuts the scene's elongated quads
    /// ([`miprad::session::mesh`]): what every solving command works on.
    pub(crate) fn load(&self, path: &Path) -> Result<(Scene, SolveSettings)> {
        let scene = load(path)?;
        let settings = self.settings(&scene)?;
        settings.validate()?;
        Ok((miprad::session::mesh(&scene, &settings), settings))
    }
}

impl SolveArgs {
    /// Checks the output paths (`--report`, `--trace`) before any work.
    pub(crate) fn check_outputs(&self) -> Result<()> {
        for p in self.report.iter().chain(&self.trace) {
            miprad::output::check_writable(p)?;
        }
        Ok(())
    }

    /// Starts recording the timeline when `--trace` was given.
    pub(crate) fn trace_session(&self, session: &mut miprad::session::Session) {
        if self.trace.is_some() {
            session.solver.enable_trace();
        }
    }

    /// Writes the timeline to `--trace`, if given.
    pub(crate) fn write_trace(
        &self,
        session: &miprad::session::Session,
        device: &str,
    ) -> Result<()> {
        if let Some(path) = &self.trace {
            let doc = miprad::trace::chrome_trace(session.solver.trace(), device);
            let bytes = serde_json::to_vec(&doc)?;
            miprad::output::write_atomic(path, &bytes)?;
            println!("trace written to {}", path.display());
        }
        Ok(())
    }
}

/// Loads a scene and prints its warnings.
pub(crate) fn load(path: &Path) -> Result<Scene> {
    let scene = Scene::load(path)?;
    for w in &scene.warnings {
        eprintln!("warning: {}", w.message);
    }
    Ok(scene)
}

/// How the image looks: shared by `render` and `view`.
#[derive(Args, Clone)]
pub(crate) struct ImageArgs {
    /// Image width in pixels (`view`: the window's; the image follows the window).
    #[arg(long, default_value_t = RenderSettings::DEFAULT_SIZE)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = RenderSettings::DEFAULT_SIZE)]
    pub height: u32,
    /// Camera as EYE,TARGET,UP,FOV_DEG: ten comma-separated numbers (default: the scene's
    /// .camera file, else a view framing the scene's bounds; `view`: the starting camera).
    #[arg(long, value_parser = parse_camera, allow_hyphen_values = true)]
    pub camera: Option<Camera>,
    /// PNG exposure in stops: radiance is scaled by 2^EV before the clamp to [0, 1] and the
    /// sRGB curve. EXR holds the unscaled radiance.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f64,
    /// Show each patch flat (nearest) instead of the bilinear reconstruction.
    #[arg(long)]
    pub show_patches: bool,
    /// Do not add the unshot power as an ambient term (Cohen et al. 1988), which is shown by default while the solution is not converged (it vanishes as the solve converges).
    #[arg(long)]
    pub no_ambient: bool,
    /// Anti-aliasing: K x K samples a pixel, box-filtered (as a path tracer's pixel averages its paths); 1 samples each pixel's centre [default: 2 for render, 1 for view]
    #[arg(long, value_name = "K")]
    pub supersample: Option<u32>,
}

impl ImageArgs {
    /// `render`'s samples a pixel along each axis unless `--supersample` says: 2 x 2 takes the
    /// Cornell box's image from 2.59 % to 2.15 % block RMS against a path tracer's (the edges'
    /// coverage), at 160 against 40 ms a 512 x 512 image on lavapipe.
    pub(crate) const RENDER_SUPERSAMPLE: u32 = 2;
    /// `view`'s: one sample a pixel, a frame in tens of milliseconds.
    pub(crate) const VIEW_SUPERSAMPLE: u32 = 1;

    /// [`ImageArgs::render_settings`] as `render` takes them.
    pub(crate) fn for_render(&self) -> RenderSettings {
        self.render_settings(Self::RENDER_SUPERSAMPLE)
    }

    /// The renderer's settings (no ambient term: it is applied per image, see `ambient`), with
    /// `default_supersample` unless `--supersample` was given.
    pub(crate) fn render_settings(&self, default_supersample: u32) -> RenderSettings {
        RenderSettings {
            width: self.width,
            height: self.height,
            camera: self.camera,
            show_patches: self.show_patches,
            ambient: None,
            supersample: self.supersample.unwrap_or(default_supersample),
        }
    }
}

impl ImageArgs {
    /// The ambient term for an image of `hierarchy` now: the unshot power's, unless
    /// `--no-ambient` (zero once nothing is unshot).
    pub(crate) fn ambient(
        &self,
        scene: &Scene,
        hierarchy: &miprad::radiosity::hierarchy::Hierarchy,
    ) -> Option<miprad::scene::Rgb> {
        (!self.no_ambient).then(|| miprad::render::ambient_term(scene, hierarchy))
    }
}

pub(crate) fn parse_camera(s: &str) -> std::result::Result<Camera, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|e| format!("{t:?}: {e}")))
        .collect::<std::result::Result<_, _>>()?;
    if v.len() != 10 {
        return Err(format!(
            "expected 10 numbers EYE(3),TARGET(3),UP(3),FOV_DEG, got {}",
            v.len()
        ));
    }
    let camera = Camera {
        eye: DVec3::new(v[0], v[1], v[2]),
        target: DVec3::new(v[3], v[4], v[5]),
        up: DVec3::new(v[6], v[7], v[8]),
        fov_y_deg: v[9],
    };
    miprad::render::camera_frame(&camera).map_err(|e| e.to_string())?;
    Ok(camera)
}

/// A progress bar on a terminal, nothing otherwise.
pub(crate) fn progress_bar(limit: Option<usize>) -> Option<ProgressBar> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = match limit {
        Some(n) => ProgressBar::new(n as u64),
        None => ProgressBar::new_spinner(),
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} shot {pos}{len} {msg} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    Some(bar)
}

pub(crate) fn shot_progress(bar: &Option<ProgressBar>) -> impl FnMut(&ShotRecord) + '_ {
    move |r: &ShotRecord| {
        if let Some(b) = bar {
            b.set_position(r.index as u64 + 1);
            b.set_message(format!("unshot {:.4}", r.unshot_fraction));
        }
    }
}

/// The timing table, the power balance and the per-object radiosity of a solve.
pub(crate) fn print_summary(report: &Report) {
    for w in report.solve_warnings() {
        eprintln!("warning: {}", w.message);
    }
    print!("{}", report.timing_table());
    let stop = &report.stop;
    println!(
        "stopped: {}; estimated error {:.3} % (largest channel), return fraction {:.3}, closure error {:.1e}",
        stop.reason
            .map(|r| serde_json::to_value(r).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default())
            .unwrap_or_else(|| "not yet".into()),
        100.0 * stop.error_estimate.iter().copied().fold(0.0, f64::max),
        stop.return_fraction.iter().copied().fold(0.0, f64::max),
        stop.max_closure_error
    );
    println!(
        "unshot fraction {:.5}; power emitted {:.4e}, total {:.4e} (per channel summed)",
        report.unshot_fraction,
        report.power.emitted.iter().sum::<f64>(),
        report.power.total.iter().sum::<f64>()
    );
    for o in &report.objects {
        println!(
            "  {:<20} area {:>10.4}  B = [{:.4}, {:.4}, {:.4}]",
            o.name, o.area, o.mean_radiosity[0], o.mean_radiosity[1], o.mean_radiosity[2]
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use miprad::{Error, Setting};

    #[derive(Parser)]
    struct Solve {
        #[command(flatten)]
        solve: SolveArgs,
    }

    fn settings(args: &[&str]) -> miprad::Result<SolveSettings> {
        let parsed = Solve::try_parse_from(std::iter::once("solve").chain(args.iter().copied()))
            .expect("parses");
        let scene = Scene::from_polygons("empty", Vec::new(), Vec::new());
        let s = match parsed.solve.settings(&scene) {
            Ok(s) => s,
            Err(e) => return Err(e.downcast::<Error>().expect("a library error")),
        };
        s.validate().map(|()| s)
    }

    fn refused(args: &[&str]) -> Setting {
        match settings(args) {
            Err(Error::Setting { setting, .. }) => setting,
            other => panic!(
                "{args:?}: expected a setting error, got {:?}",
                other.map(|_| ())
            ),
        }
    }

    #[test]
    fn options_not_given_keep_the_librarys_defaults() {
        let scene = Scene::from_polygons("empty", Vec::new(), Vec::new());
        let library = SolveSettings::for_scene(&scene);
        let cli = settings(&[]).unwrap();
        assert_eq!(cli.accel, Acceleration::Auto);
        assert_eq!(
            serde_json::to_value(&cli).unwrap(),
            serde_json::to_value(&library).unwrap()
        );
    }

    #[test]
    fn contradictory_resolutions_are_refused_not_clamped() {
        assert_eq!(
            refused(&["--hemicube", "64", "--hemicube-min", "128"]),
            Setting::MinRes
        );
        // Only the largest given: the default smallest follows it down.
        let s = settings(&["--hemicube", "32"]).unwrap();
        assert_eq!((s.max_res, s.min_res), (32, 32));
        assert_eq!(refused(&["--overshoot", "--relax"]), Setting::Acceleration);
        assert_eq!(
            refused(&["--accel", "plain", "--relax"]),
            Setting::Acceleration
        );
        assert_eq!(
            settings(&["--accel", "relax", "--relax"]).unwrap().accel,
            Acceleration::Relax
        );
        assert_eq!(
            settings(&["--overshoot"]).unwrap().accel,
            Acceleration::Overshoot
        );
        assert_eq!(refused(&["--tolerance", "0"]), Setting::Tolerance);
        assert_eq!(refused(&["--shots", "0"]), Setting::Shots);
        assert_eq!(refused(&["--until", "1.5"]), Setting::Until);
        assert_eq!(refused(&["--max-aspect", "0.5"]), Setting::MaxAspect);
    }
}
