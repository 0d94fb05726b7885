//! `miprad bench SCENE.obj`: the variant sweep of [`miprad::bench`], with a progress bar; prints
//! the reference's own error, the Pareto table, the comparisons and the paths written.

use super::args::{load, DeviceArgs};
use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use miprad::bench::{self, BenchSettings};
use miprad::output::check_writable;
use miprad::radiosity::solver::SolveSettings;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args, Clone)]
pub(crate) struct BenchArgs {
    /// The scene (.obj).
    pub scene: PathBuf,
    /// Output directory for results.csv, pareto.md and error_vs_time.svg.
    #[arg(long, default_value = "bench-out")]
    pub out: PathBuf,
    /// A small sweep (CI-sized): R 64 and 128, LOD bias 0.5 and 1.5, at most 256 shots, until 1 %.
    #[arg(long)]
    pub quick: bool,
    /// Reference subdivision level of every polygon, 4^L patches each (default: the finest up to
    /// 4, quick 3, within 4096 patches).
    #[arg(long)]
    pub reference_level: Option<u8>,
    #[arg(long, value_name = "N", help = format!(
        "The reference is path-traced with N paths per patch (no discretisation error; its own error estimate is its noise); 0: the patch solve instead [default: {}, quick {}]",
        miprad::bench::REFERENCE_PATHS, miprad::bench::QUICK_REFERENCE_PATHS))]
    pub reference_paths: Option<u32>,
    #[arg(long, value_name = "F", help = format!(
        "With a path-traced reference: trace more paths than --reference-paths (in further rounds, up to {}x) while its RMS noise over the lit patches is above F; 0: --reference-paths only [default: {}, quick 0]",
        miprad::reference::path::MAX_PATH_SCALE, miprad::bench::REFERENCE_NOISE))]
    pub reference_noise: Option<f64>,
    /// With --reference-paths 0: reference visibility rays per patch pair, two independent sets
    /// of half each (default 256, quick 128).
    #[arg(long)]
    pub reference_rays: Option<u32>,
    /// With --reference-paths 0: reference receiver points, each patch valued over K x K sub-patch centres and (K+1) x (K+1) corners (default 2^(5 - level), at most 8).
    #[arg(long, value_name = "K")]
    pub reference_points: Option<u32>,
    /// Where the reference is cached (default: the output directory).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Shot cap per configuration (default 4096; quick 256); checkpoints at powers of two.
    #[arg(long)]
    pub max_shots: Option<usize>,
    /// Stop a configuration at unshot power F of emitted, per polygon and per leaf (an
    /// overshoot's debts count) (default 1e-3; quick 1e-2).
    #[arg(long)]
    pub until: Option<f64>,
    #[arg(long, help = format!(
        "Cut quads longer than A times their width before solving, as `solve` does (0: keep whole) [default: {}]",
        miprad::radiosity::hierarchy::HierarchySettings::DEFAULT_MAX_ASPECT))]
    pub max_aspect: Option<f64>,
    /// The error budget instead of the sweep: the default settings, then each of
    /// --shooter-size, --patch-size, --hemicube, --hemicube-min, --lod-bias and --near-receiver
    /// alone one step coarser and two finer, each to --until; prints the table with the
    /// observed orders and writes budget.md.
    #[arg(long)]
    pub budget: bool,
    /// With --budget: each row the mean of K solves, the LOD bias moved by 0.01 x -1, +1, -2,
    /// +2, ... in all but the first (their order of shots differs), with the lit errors' spread
    /// (1 to 9) [default: 1].
    #[arg(long, value_name = "K", requires = "budget")]
    pub repeats: Option<usize>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

pub(crate) fn bench(args: &BenchArgs) -> Result<()> {
    // The bench's configurations share the default hierarchy settings, hence one cut.
    let scene = load(&args.scene)?;
    let mut base = SolveSettings::for_scene(&scene);
    if let Some(a) = args.max_aspect {
        base.hierarchy.max_aspect = a;
    }
    base.validate()?;
    let scene = miprad::session::mesh(&scene, &base);
    std::fs::create_dir_all(&args.out)?;
    check_writable(&args.out.join("results.csv"))?;
    let cache = args.cache.clone().unwrap_or_else(|| args.out.clone());
    let mut settings = BenchSettings::new(&scene, args.quick, args.out.clone(), cache);
    settings.hierarchy = Some(base.hierarchy.clone());
    if let Some(l) = args.reference_level {
        settings.reference.level = l;
    }
    if let Some(r) = args.reference_rays {
        settings.reference.rays = r;
    }
    if let Some(k) = args.reference_points {
        settings.reference.receiver_points = k;
    }
    if let Some(n) = args.reference_paths {
        settings.reference.paths = n;
    }
    if let Some(f) = args.reference_noise {
        settings.reference.noise = f;
    }
    if let Some(n) = args.max_shots {
        settings.checkpoints = bench::powers_of_two(n);
    }
    if let Some(u) = args.until {
        settings.until = u;
    }
    let gpu = miprad::session::open_gpu(&args.device.desc())?;
    if args.budget {
        return budget(&gpu, &scene, &base, &settings, args.repeats.unwrap_or(1));
    }
    eprintln!(
        "{} configurations on {}; reference {} (computed once, then cached in {})",
        settings.configs.len(),
        gpu.name,
        settings.reference.describe(),
        settings.cache_dir.display()
    );

    let bar = std::io::stderr().is_terminal().then(|| {
        let b = ProgressBar::new(settings.configs.len() as u64);
        b.set_style(
            ProgressStyle::with_template("{spinner} {pos}/{len} {wide_bar} {msg} [{elapsed}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message("reference");
        b
    });
    let configs = settings.configs.clone();
    let summary = bench::run(&gpu, &scene, &settings, |done, _total| {
        if let Some(b) = &bar {
            b.set_position(done as u64);
            b.set_message(configs.get(done).map(|c| c.label()).unwrap_or_default());
        }
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }

    println!("{}", bench::reference_line(&summary));
    println!(
        "{} configurations, {} checkpoints in {:.1} s on {}\n",
        summary.configs.len(),
        summary.checkpoints.len(),
        summary.sweep_s,
        summary.device
    );
    for m in bench::Measure::BOTH {
        println!("Pareto front (time, RMS error over {}):\n", m.title());
        print!("{}", bench::pareto_table(&summary, m));
        println!();
    }
    print!("{}", bench::comparisons(&summary, bench::Measure::Lit));
    println!();
    for p in &summary.written {
        println!("written: {}", p.display());
    }
    Ok(())
}

/// `--budget`: the reference, then the budget's solves; the table to stdout and budget.md.
fn budget(
    gpu: &miprad::vk::Gpu,
    scene: &miprad::scene::Scene,
    base: &SolveSettings,
    settings: &BenchSettings,
    repeats: usize,
) -> Result<()> {
    bench::check_repeats(repeats)?;
    let path = settings.out_dir.join("budget.md");
    check_writable(&path)?;
    eprintln!(
        "error budget on {}; reference {} (cached in {})",
        gpu.name,
        settings.reference.describe(),
        settings.cache_dir.display()
    );
    let reference =
        miprad::reference::solve_cached(scene, &settings.reference, &settings.cache_dir)?;
    let cap = settings.checkpoints.last().copied().unwrap_or(4096);
    let rows = bench::budget(
        gpu,
        scene,
        base,
        &reference,
        &[-1, 1, 2],
        settings.until,
        cap,
        repeats,
        |done, total| eprintln!("budget: {done}/{total} solves"),
    )?;
    miprad::session::check_validation(gpu)?;
    let table = bench::budget_table(&rows, reference.own_error.lit.total);
    let how = if repeats > 1 {
        format!("each row the mean of {repeats} solves (the LOD bias moved by 0.01 x -1, +1, ... in all but the first) with the spread of their lit error")
    } else {
        "one solve a row".to_string()
    };
    let text = format!(
        "# Error budget: {}\n\nEach knob moved alone from the defaults, every solve to unshot {} of the emitted power (at most {cap} shots), {how}, against the reference ({}); RMS over the lit patches, the same less the reference's noise, largest lit patch, RMS over all patches (where the reference is dark, against a floor of 1e-6 of its mean radiosity: any light there counts as a very large relative error, so this column is for scenes lit everywhere); order: log2 of the lit error's fall (less noise) per halving.\n\n{table}",
        scene.name, settings.until, settings.reference.describe()
    );
    print!("{table}");
    miprad::output::write_atomic(&path, text.as_bytes())?;
    println!("written: {}", path.display());
    Ok(())
}
