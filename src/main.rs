//! The command line: `miprad solve | render | bench | view | info | devices`.
//! Every failure ends as one `error: ...` line on stderr and exit code 1.

mod cli_bench;
mod cli_render;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::AcosMode;
use miprad::radiosity::solver::{ShotRecord, SolveSettings};
use miprad::scene::Scene;
use miprad::vk::GpuDesc;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "miprad",
    version,
    about = "Hierarchical progressive radiosity with mipmapped ID textures and analytic form factors on Vulkan"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve a scene and print the timing table; optionally write a JSON report.
    Solve {
        /// The scene (.obj with its .mtl; an optional STEM.camera beside it).
        scene: PathBuf,
        #[command(flatten)]
        solve: SolveArgs,
    },
    /// Load a scene, validate it, and print what was found and which device would be used.
    Info {
        scene: PathBuf,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Solve, then render a camera view to EXR (linear radiance) or PNG (sRGB).
    Render(cli_render::RenderArgs),
    /// A window showing the solution update shot by shot.
    View(cli_render::ViewArgs),
    /// Sweep the variants and settings, recording error against run time.
    Bench(cli_bench::BenchArgs),
    /// List the Vulkan devices.
    Devices,
}

#[derive(Args, Clone)]
pub(crate) struct DeviceArgs {
    /// Enable the Vulkan validation layer; any warning or error fails the run.
    #[arg(long)]
    pub validate: bool,
    /// Use the first device whose name contains this (also: env MIPRAD_DEVICE).
    #[arg(long)]
    pub device: Option<String>,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum FfArg {
    Hemicube,
    Analytic,
    Hybrid,
    HybridClamp,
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
    /// Stop when unshot power falls to F times the emitted power (default 0.01 when --shots is not given either).
    #[arg(long)]
    pub until: Option<f64>,
    /// Form-factor variant.
    #[arg(long, value_enum, default_value = "hybrid-clamp")]
    pub ff: FfArg,
    /// Largest hemicube resolution R (top face R x R); each shot picks R from its power.
    #[arg(long, default_value_t = 256)]
    pub hemicube: u32,
    /// Smallest hemicube resolution.
    #[arg(long, default_value_t = 64)]
    pub hemicube_min: u32,
    /// Mip LOD bias: positive links coarser nodes (0.5 makes nearest-mip a floor: texels of 1-2 pixels).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub lod_bias: f32,
    /// Deepest quadtree level of any polygon (at most 12).
    #[arg(long, default_value_t = 10)]
    pub max_level: u8,
    /// Target leaf size in scene units (default: scene diagonal / 128).
    #[arg(long)]
    pub patch_size: Option<f64>,
    /// Smallest shooter size in scene units (default: scene diagonal / 16).
    #[arg(long)]
    pub shooter_size: Option<f64>,
    /// Cut quads longer than A times their width into near-square pieces (0: keep every polygon whole).
    #[arg(long, default_value_t = 4.0)]
    pub max_aspect: f64,
    /// Edge angles in the form factor: exact (atan2) or the paper's 2048-entry table.
    #[arg(long, value_enum, default_value = "exact")]
    pub acos: AcosArg,
    /// Accelerate convergence by overshooting (each shooter also sends its share of the ambient unshot radiosity).
    #[arg(long)]
    pub overshoot: bool,
    /// Accelerate convergence by over-relaxation (shoot omega times the unshot radiosity, omega from the mean reflectance).
    #[arg(long)]
    pub relax: bool,
    /// Run everything, leaving nothing out (for comparison with the default).
    #[arg(long)]
    pub no_leave_out: bool,
    /// Timing floor: the same pass with a trivial ID-only fragment shader (results meaningless).
    #[arg(long)]
    pub floor_shader: bool,
    /// Write the JSON report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl SolveArgs {
    pub(crate) fn settings(&self, scene: &Scene) -> SolveSettings {
        let mut s = SolveSettings::for_scene(scene);
        s.shots = self.shots;
        s.until = self.until;
        s.floor_shader = self.floor_shader;
        s.overshoot = self.overshoot;
        s.relax = self.relax;
        s.hierarchy.leave_out = !self.no_leave_out;
        s.variant = match self.ff {
            FfArg::Hemicube => Variant::Hemicube,
            FfArg::Analytic => Variant::Analytic,
            FfArg::Hybrid => Variant::Hybrid,
            FfArg::HybridClamp => Variant::HybridClamp,
        };
        s.max_res = self.hemicube;
        s.min_res = self.hemicube_min.min(self.hemicube);
        s.lod_bias = self.lod_bias;
        s.acos = match self.acos {
            AcosArg::Exact => AcosMode::Exact,
            AcosArg::Table => AcosMode::Table,
        };
        s.hierarchy.max_level = self.max_level;
        if let Some(p) = self.patch_size {
            s.hierarchy.patch_size = p;
        }
        if let Some(p) = self.shooter_size {
            s.hierarchy.shooter_size = p;
        }
        s.hierarchy.max_aspect = self.max_aspect;
        s
    }

    /// Loads the scene, builds and checks the settings, and cuts the scene's elongated quads
    /// ([`miprad::run::mesh`]): what every solving command works on.
    pub(crate) fn load(&self, path: &Path) -> Result<(Scene, SolveSettings)> {
        let scene = load(path)?;
        let settings = self.settings(&scene);
        settings.validate()?;
        Ok((miprad::run::mesh(&scene, &settings), settings))
    }
}

impl DeviceArgs {
    pub(crate) fn desc(&self) -> GpuDesc {
        GpuDesc {
            validate: self.validate,
            device_name: self.device.clone(),
        }
    }
}

pub(crate) fn load(path: &Path) -> Result<Scene> {
    let scene = Scene::load(path)?;
    for w in &scene.warnings {
        eprintln!("warning: {w}");
    }
    Ok(scene)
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

fn solve_command(scene_path: &Path, args: &SolveArgs) -> Result<()> {
    if let Some(r) = &args.report {
        check_writable(r)?;
    }
    let (scene, settings) = args.load(scene_path)?;
    let gpu = miprad::run::open_gpu(&args.device.desc())?;
    let bar = progress_bar(settings.shots);
    let solved = miprad::run::solve(&gpu, &scene, &settings, shot_progress(&bar))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let report = &solved.report;
    print_summary(report);
    if let Some(path) = &args.report {
        report.write(path)?;
        println!("report written to {}", path.display());
    }
    Ok(())
}

/// The timing table, the power balance and the per-object radiosity of a solve.
pub(crate) fn print_summary(report: &miprad::radiosity::report::Report) {
    for w in report.solve_warnings() {
        eprintln!("warning: {w}");
    }
    print!("{}", report.timing_table());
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

/// Fails before any work when `path`'s directory does not exist or is not writable.
pub(crate) fn check_writable(path: &Path) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let probe = dir.join(format!(".miprad-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").with_context(|| format!("cannot write to {}", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

fn info_command(scene_path: &Path, args: &DeviceArgs) -> Result<()> {
    let scene = load(scene_path)?;
    let settings = SolveSettings::for_scene(&scene);
    let scene = miprad::run::mesh(&scene, &settings);
    let hierarchy = miprad::radiosity::hierarchy::Hierarchy::new(&scene, &settings.hierarchy)?;
    println!(
        "{}: {} polygons ({} in the file, {} of them cut at aspect > {}, {} T-junctions stitched) in {} objects, {} emitters; {} nodes, {} leaves at patch size {:.4}",
        scene_path.display(),
        scene.polygons.len(),
        scene.source_polygons,
        scene.split_polygons,
        settings.hierarchy.max_aspect,
        scene.polygons.iter().map(|p| p.stitches.len()).sum::<usize>(),
        scene.objects.len(),
        scene.polygons.iter().filter(|p| p.is_emitter()).count(),
        hierarchy.node_count(),
        hierarchy.leaf_count(),
        settings.hierarchy.patch_size
    );
    if let Some(c) = &scene.camera {
        println!(
            "camera: eye {:?} target {:?} up {:?} fov {} deg",
            c.eye, c.target, c.up, c.fov_y_deg
        );
    }
    let gpu = miprad::run::open_gpu(&args.desc())?;
    println!("device: {}", gpu.name);
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Solve { scene, solve } => solve_command(&scene, &solve),
        Command::Info { scene, device } => info_command(&scene, &device),
        Command::Render(args) => cli_render::render(&args),
        Command::View(args) => cli_render::view(&args),
        Command::Bench(args) => cli_bench::bench(&args),
        Command::Devices => {
            for d in miprad::vk::context::list_devices()? {
                println!("{d}");
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so `miprad info x.obj | head` would panic in println!; restore the
    // default action and end quietly like any Unix tool when the reader goes away.
    // SAFETY: called first thing, before any thread exists; SIG_DFL is always valid.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print and exit 0 as usual.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            eprint!("{e}");
            return ExitCode::FAILURE;
        }
        Err(e) => {
            // A bad command line is a failure like any other: one line, exit 1.
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("invalid command line");
            eprintln!("error: {}", first.trim_start_matches("error: "));
            return ExitCode::FAILURE;
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes, skipping a cause its parent already spells out.
            let mut line = String::new();
            for cause in e.chain().map(|c| c.to_string()) {
                if !line.contains(&cause) {
                    if !line.is_empty() {
                        line.push_str(": ");
                    }
                    line.push_str(&cause);
                }
            }
            eprintln!("error: {line}");
            ExitCode::FAILURE
        }
    }
}
