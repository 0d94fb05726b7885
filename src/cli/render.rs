//! `miprad render`: solve (or load a saved solution, `--solution`), then render a camera view
//! to EXR (linear radiance) or PNG (sRGB), optionally every K shots as the solution converges,
//! or one image per camera of a camera path (`--camera-path`, `--frames`). The device, atlas
//! and renderer are made once for all images. `--reference` renders the CPU reference instead
//! of a solve, `--difference FILE` also writes the solve's relative difference to it in false
//! colour ([`miprad::difference`]); the reference's defaults are the bench's.

use super::args::{parse_camera, print_summary, progress_bar, shot_progress, ImageArgs, SolveArgs};
use super::solve::{load_solution, SolutionArgs, NOT_WITH_SOLUTION, SHAPING};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use miprad::bench::{BenchSettings, REFERENCE_PATCH_BUDGET};
use miprad::difference::{self, Difference, DEFAULT_FULL_SCALE};
use miprad::output::write_atomic;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::reference::{self, Reference, ReferenceSettings};
use miprad::render::{
    camera_frame, check_output_path, render_image, write_image, RenderSettings, Renderer,
};
use miprad::scene::{Camera, Scene};
use miprad::vk::Gpu;
use std::path::{Path, PathBuf};

#[derive(Args, Clone)]
pub(crate) struct RenderArgs {
    /// The scene (.obj).
    pub scene: PathBuf,
    /// Output image: .exr (linear radiance) or .png (sRGB).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[command(flatten)]
    pub solve: SolveArgs,
    #[command(flatten)]
    pub saved: SolutionArgs,
    #[command(flatten)]
    pub image: ImageArgs,
    /// Also write OUT-0001.EXT, OUT-0002.EXT, ... every K shots.
    #[arg(long)]
    pub every: Option<usize>,
    /// Render this saved solution (from `solve --save`) instead of solving; the options that
    /// shape or stop a solve do not apply.
    #[arg(long, value_name = "SOLUTION.mrad", conflicts_with_all = SHAPING,
          conflicts_with_all = NOT_WITH_SOLUTION, conflicts_with = "every")]
    pub solution: Option<PathBuf>,
    /// Render one image per camera of FILE, a camera per line in the --camera syntax
    /// (EYE,TARGET,UP,FOV; `#` starts a comment), to OUT-0001.EXT, OUT-0002.EXT, ...
    #[arg(long, value_name = "FILE", conflicts_with_all = ["camera", "every"])]
    pub camera_path: Option<PathBuf>,
    /// With --camera-path: N images evenly along the path from its first camera to its last,
    /// eye, target, up and field of view interpolated linearly between consecutive cameras.
    #[arg(long, value_name = "N", requires = "camera_path")]
    pub frames: Option<usize>,
    #[command(flatten)]
    pub reference: ReferenceArgs,
    /// Render the view by path tracing on the CPU instead of solving, N paths per pixel (an
    /// image free of any patch or hemicube, to compare a solve's image with; --compare). The
    /// options that shape or stop a solve do not apply.
    #[arg(long, value_name = "N", conflicts_with_all = NOT_WITH_REFERENCE,
          conflicts_with_all = ["uses_reference", "camera_path"],
          value_parser = clap::value_parser!(u32).range(1..))]
    pub path_traced: Option<u32>,
    /// After writing the image (.exr), compare it with IMAGE.exr (the same view and size, e.g.
    /// from --path-traced): print the RMS and the mean of the relative difference of luminance
    /// over 8 x 8-pixel blocks, leaving out the blocks that hold a light, the dark ones and
    /// those on the view's outline (a pixel of IMAGE.exr that sees nothing).
    #[arg(long, value_name = "IMAGE.exr", conflicts_with = "camera_path")]
    pub compare: Option<PathBuf>,
    /// With --compare: also write the blocks' relative differences as a false-colour PNG: red
    /// where ours is brighter, blue where darker, white where equal, full colour at
    /// --difference-scale; grey: the blocks left out; a colour bar below
    #[arg(long, value_name = "FILE.png", requires = "compare")]
    pub compare_map: Option<PathBuf>,
}

/// What `--reference` excludes: the options that shape a solve (but `--max-aspect`, which cuts
/// the scene for the reference as for a solve), stop it, report, save or resume it, and a saved
/// solution. Clap ids.
pub(crate) const NOT_WITH_REFERENCE: [&str; 33] = [
    "ff",
    "hemicube",
    "hemicube_min",
    "lod_bias",
    "near_receiver",
    "max_level",
    "patch_size",
    "shooter_size",
    "strong_shooter",
    "near_shooter",
    "acos",
    "accel",
    "overshoot",
    "relax",
    "no_closure",
    "centre_shots",
    "refine_links",
    "refine_strong",
    "piece_shooters",
    "batch",
    "no_draw_ahead",
    "no_leave_out",
    "floor_shader",
    "no_depth_prepass",
    "shots",
    "until",
    "tolerance",
    "report",
    "trace",
    "save",
    "resume",
    "every",
    "solution",
];

/// The CPU reference of `--reference` and `--difference`: its level, rays and cache, with the
/// bench's names and defaults ([`BenchSettings::default_reference`]).
#[derive(Args, Clone)]
pub(crate) struct ReferenceArgs {
    /// Render the CPU reference solution instead of solving (computed, or loaded from --cache),
    /// through the same renderer; the options that shape or stop a solve do not apply, but
    /// --max-aspect cuts the scene for it as for a solve.
    #[arg(long, group = "uses_reference", conflicts_with_all = NOT_WITH_REFERENCE)]
    pub reference: bool,
    /// Also write a false-colour image of the solution's relative difference to the CPU
    /// reference, per reference patch: red where ours is brighter, blue where darker, white where
    /// equal, full colour at --difference-scale; grey: patches the reference leaves dark, which
    /// the measure does not count; a colour bar below, from -scale (left) to +scale (right).
    /// Prints the area-weighted RMS relative difference over the lit patches (the bench's) and
    /// every object's mean against the reference's.
    #[arg(
        long,
        value_name = "FILE.png",
        group = "uses_reference",
        conflicts_with = "camera_path"
    )]
    pub difference: Option<PathBuf>,
    #[arg(long, value_name = "F", help = format!(
        "With --difference or --compare-map: the relative difference shown in full colour [default: {} (20 %)]",
        DEFAULT_FULL_SCALE))]
    pub difference_scale: Option<f64>,
    /// With --difference: also write every reference patch as a CSV row (polygon, object,
    /// node, centre, area, lit, both radiosities and the relative error the measure averages,
    /// signed), to find which patches hold the error
    #[arg(long, value_name = "FILE.csv", requires = "difference")]
    pub patch_errors: Option<PathBuf>,
    #[arg(long, value_name = "L", requires = "uses_reference", help = format!(
        "Reference subdivision level of every polygon, 4^L patches each [default: the finest up to 4 within {} patches, as the bench's]",
        REFERENCE_PATCH_BUDGET))]
    pub reference_level: Option<u8>,
    #[arg(long, value_name = "N", requires = "uses_reference", help = format!(
        "With --reference-paths 0: reference visibility rays per patch pair, two independent sets of half each [default: {}, as the bench's]",
        BenchSettings::default_reference(&miprad::scene::Scene::from_polygons("", Vec::new(), Vec::new()), false).rays))]
    pub reference_rays: Option<u32>,
    /// With --reference-paths 0: reference receiver points, each patch valued over K x K sub-patch centres and (K+1) x (K+1) corners [default: 2^(5 - level), at most 8, as the bench's].
    #[arg(long, value_name = "K", requires = "uses_reference")]
    pub reference_points: Option<u32>,
    /// With --difference: also trace N paths per object (points uniform over its area) with a
    /// Monte Carlo path tracer, an oracle free of any patch discretisation, and print every
    /// object's mean in the solution, the reference and the path tracer (with its standard
    /// error).
    #[arg(long, value_name = "N", requires = "difference",
          value_parser = clap::value_parser!(u64).range(2..))]
    pub object_paths: Option<u64>,
    #[arg(long, value_name = "N", requires = "uses_reference", help = format!(
        "The reference is path-traced: every patch the mean of N Monte Carlo paths from points uniform over it, with no discretisation error; its own error estimate is its noise, which the printed differences also hold (taken out in quadrature where printed so). 0: the patch solve instead (--reference-rays, --reference-points) [default: {}, as the bench's]",
        miprad::bench::REFERENCE_PATHS))]
    pub reference_paths: Option<u32>,
    #[arg(long, value_name = "F", requires = "uses_reference", help = format!(
        "With a path-traced reference: trace more paths than --reference-paths (in further rounds, up to {}x) while its RMS noise over the lit patches is above F; 0: --reference-paths only [default: {}, as the bench's]",
        miprad::reference::path::MAX_PATH_SCALE, miprad::bench::REFERENCE_NOISE))]
    pub reference_noise: Option<f64>,
    /// Where the reference is cached (default: the output image's directory).
    #[arg(long, value_name = "DIR", requires = "uses_reference")]
    pub cache: Option<PathBuf>,
}

impl ReferenceArgs {
    /// The reference's settings for `scene`: the bench's defaults with what the user gave.
    fn settings(&self, scene: &Scene) -> ReferenceSettings {
        let mut s = BenchSettings::default_reference(scene, false);
        if let Some(l) = self.reference_level {
            s.level = l;
        }
        if let Some(r) = self.reference_rays {
            s.rays = r;
        }
        if let Some(k) = self.reference_points {
            s.receiver_points = k;
        }
        if let Some(n) = self.reference_paths {
            s.paths = n;
        }
        if let Some(f) = self.reference_noise {
            s.noise = f;
        }
        s
    }

    /// The reference of `scene`, computed or loaded from the cache (`--cache`, else the
    /// directory of `output`), with a line saying which and what it is.
    fn solve(&self, scene: &Scene, output: &Path) -> Result<Reference> {
        let s = self.settings(scene);
        let dir = match &self.cache {
            Some(d) => d.clone(),
            None => output
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
        };
        let file = reference::cache_path(scene, &s, &dir);
        let cached = file.exists();
        let t = std::time::Instant::now();
        let r = reference::solve_cached(scene, &s, &dir)?;
        println!(
            "reference: {} ({} patches), own error estimate {:.2} % RMS; {} in {:.1} s ({})",
            s.describe(),
            r.stats.patches,
            100.0 * r.error_estimate,
            if cached { "loaded" } else { "computed" },
            t.elapsed().as_secs_f64(),
            file.display()
        );
        Ok(r)
    }
}

/// `OUT-0001.png` for `OUT.png` and index 1.
fn numbered(path: &Path, index: usize) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}-{index:04}.{ext}"))
}

/// `camera` in the `--camera` syntax; Rust prints the shortest decimal that reads back as the
/// same `f64`, so the text gives the same camera again.
pub(crate) fn camera_arg(c: &Camera) -> String {
    let mut v: Vec<f64> = [c.eye, c.target, c.up]
        .iter()
        .flat_map(|p| p.to_array())
        .collect();
    v.push(c.fov_y_deg);
    v.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
}

/// The cameras of a camera-path file: one per line in the `--camera` syntax; `#` starts a
/// comment, blank lines are skipped. Errors name the file and line.
pub(crate) fn read_camera_path(path: &Path) -> Result<Vec<Camera>> {
    let text = std::fs::read_to_string(path).map_err(|e| miprad::Error::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let mut cameras = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let body = line.split('#').next().unwrap_or_default().trim();
        if body.is_empty() {
            continue;
        }
        let c = parse_camera(body)
            .map_err(|e| anyhow!("camera path {}:{}: {e}", path.display(), n + 1))?;
        cameras.push(c);
    }
    if cameras.is_empty() {
        bail!("camera path {}: no cameras in it", path.display());
    }
    Ok(cameras)
}

/// `count` cameras evenly along `keys` (the first and, for `count > 1`, the last included):
/// frame `i` at `t = i (K - 1) / (count - 1)` keyframe steps, linear in eye, target, up and
/// field of view within the step (no easing, no arc-length spacing).
pub(crate) fn interpolate(keys: &[Camera], count: usize) -> Vec<Camera> {
    let steps = keys.len().saturating_sub(1);
    (0..count)
        .map(|i| {
            if steps == 0 || count == 1 {
                return keys[0];
            }
            if i == count - 1 {
                return keys[steps];
            }
            let t = i as f64 * steps as f64 / (count - 1) as f64;
            let k = (t.floor() as usize).min(steps - 1);
            let f = t - k as f64;
            let (a, b) = (keys[k], keys[k + 1]);
            Camera {
                eye: a.eye + (b.eye - a.eye) * f,
                target: a.target + (b.target - a.target) * f,
                up: a.up + (b.up - a.up) * f,
                fov_y_deg: a.fov_y_deg + (b.fov_y_deg - a.fov_y_deg) * f,
            }
        })
        .collect()
}

/// The cameras of `--camera-path` and `--frames`, each checked, or `None` for one image.
fn cameras(args: &RenderArgs) -> Result<Option<Vec<Camera>>> {
    let Some(path) = &args.camera_path else {
        return Ok(None);
    };
    let keys = read_camera_path(path)?;
    let cams = match args.frames {
        Some(0) => bail!("invalid setting --frames: must be at least 1"),
        Some(n) => interpolate(&keys, n),
        None => keys,
    };
    for (i, c) in cams.iter().enumerate() {
        camera_frame(c)
            .with_context(|| format!("camera path {}: image {}", path.display(), i + 1))?;
    }
    Ok(Some(cams))
}

/// Renders the final image(s) of `hierarchy` and writes them: `args.output`, or one numbered
/// image per camera. Validation is checked before each image is written.
fn write_views(
    gpu: &Gpu,
    renderer: &mut Renderer,
    scene: &Scene,
    hierarchy: &Hierarchy,
    args: &RenderArgs,
    cameras: Option<&[Camera]>,
) -> Result<Vec<PathBuf>> {
    let Some(cameras) = cameras else {
        let img = renderer.render(scene, hierarchy)?;
        miprad::session::check_validation(gpu)?;
        write_image(&args.output, &img, args.image.exposure)?;
        println!("wrote {}", args.output.display());
        return Ok(vec![args.output.clone()]);
    };
    let mut written = Vec::new();
    for (i, c) in cameras.iter().enumerate() {
        renderer.set_camera(*c)?;
        // The first image uploads the atlas; the others reuse it.
        let img = if i == 0 {
            renderer.render(scene, hierarchy)?
        } else {
            renderer.render_uploaded()?
        };
        miprad::session::check_validation(gpu)?;
        let path = numbered(&args.output, i + 1);
        write_image(&path, &img, args.image.exposure)?;
        println!("wrote {} camera {}", path.display(), camera_arg(c));
        written.push(path);
    }
    Ok(written)
}

fn print_timing(renderer: &Renderer, args: &RenderArgs) {
    let t = renderer.timing();
    println!(
        "image {}x{}: GPU upload {:.3} ms, raster {:.3} ms, readback {:.3} ms",
        args.image.width,
        args.image.height,
        1e3 * t.upload_s,
        1e3 * t.raster_s,
        1e3 * t.readback_s
    );
}

pub(crate) fn render(args: &RenderArgs) -> Result<()> {
    check_output_path(&args.output)?;
    if let Some(d) = &args.reference.difference {
        check_output_path(d)?;
        if d == &args.output {
            bail!("--difference {} is also the output image", d.display());
        }
    }
    if let Some(f) = args.reference.difference_scale {
        if args.reference.difference.is_none() && args.compare_map.is_none() {
            bail!("--difference-scale needs --difference or --compare-map");
        }
        difference::check_full_scale(f)?;
    }
    if let Some(m) = &args.compare_map {
        check_output_path(m)?;
        if m == &args.output || Some(m) == args.reference.difference.as_ref() {
            bail!("--compare-map {} is also an output image", m.display());
        }
    }
    if let Some(p) = &args.reference.patch_errors {
        miprad::output::check_writable(p)?;
        if p == &args.output || Some(p) == args.reference.difference.as_ref() {
            bail!("--patch-errors {} is also an output image", p.display());
        }
    }
    args.solve.check_outputs()?;
    if args.every == Some(0) {
        bail!("invalid setting --every: must be at least 1");
    }
    if !args.image.exposure.is_finite() {
        bail!(
            "invalid setting --exposure: {} must be finite",
            args.image.exposure
        );
    }
    if args.compare.is_some()
        && args
            .output
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            != Some("exr".into())
    {
        bail!(
            "--compare needs an .exr output (linear radiance), not {}",
            args.output.display()
        );
    }
    // Read before anything is solved or written: a bad image fails first.
    let compare_with = match &args.compare {
        Some(p) => {
            let img = read_exr(p)?;
            if (img.width, img.height) != (args.image.width, args.image.height) {
                bail!(
                    "--compare {}: {}x{}, but the image to write is {}x{} (--width, --height)",
                    p.display(),
                    img.width,
                    img.height,
                    args.image.width,
                    args.image.height
                );
            }
            Some((p, img))
        }
        None => None,
    };
    let cameras = cameras(args)?;
    if let Some(paths) = args.path_traced {
        render_path_traced(args, paths)?;
    } else if args.reference.reference {
        render_reference(args, cameras.as_deref())?;
    } else if let Some(solution) = &args.solution {
        render_saved(args, solution, cameras.as_deref())?;
    } else {
        render_solved(args, cameras.as_deref())?;
    }
    if let Some((path, theirs)) = compare_with {
        let ours = read_exr(&args.output)?;
        let (c, blocks) =
            miprad::reference::path::compare_blocks(&ours, &theirs, 8).ok_or_else(|| {
                anyhow!(
                "--compare {}: {}x{} against {}x{}, or no 8 x 8 block both lit and free of a light",
                path.display(),
                ours.width,
                ours.height,
                theirs.width,
                theirs.height
            )
            })?;
        println!(
            "compared with {} over {} blocks of 8 x 8 ({} with a light or dark and {} on the \
             view's outline left out): RMS relative difference of luminance {:.2} %, mean \
             {:+.2} %, mean luminance ratio {:.4}",
            path.display(),
            c.blocks,
            c.left_out,
            c.outline,
            100.0 * c.rms,
            100.0 * c.mean,
            c.mean_ratio
        );
        if let Some(m) = &args.compare_map {
            let scale = args
                .reference
                .difference_scale
                .unwrap_or(DEFAULT_FULL_SCALE);
            let map = difference::block_map(ours.width, ours.height, 8, &blocks, scale);
            write_image(m, &difference::with_colour_bar(&map, scale), 0.0)?;
            println!(
                "wrote {} (the blocks: red ours brighter, blue darker, full colour at {} %; grey: left out)",
                m.display(),
                (1e4 * scale).round() / 100.0
            );
        }
    }
    Ok(())
}

/// `--path-traced`: the view by the CPU path tracer, written to the output.
fn render_path_traced(args: &RenderArgs, paths: u32) -> Result<()> {
    let (scene, _) = args.solve.load(&args.scene)?;
    let camera = miprad::render::camera_for(&scene, args.image.for_render().camera);
    let t = std::time::Instant::now();
    let img = miprad::reference::path::render(
        &scene,
        &camera,
        args.image.width,
        args.image.height,
        paths,
        1,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    )?;
    write_image(&args.output, &img, args.image.exposure)?;
    println!(
        "wrote {} (path-traced, {paths} paths per pixel, {:.1} s)",
        args.output.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// An EXR image's first RGBA layer as linear radiance, row 0 at the top.
fn read_exr(path: &Path) -> Result<miprad::render::Image> {
    let read = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0.0f32; 3]; res.width() * res.height()]),
        |px: &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px.1[pos.y() * px.0 + pos.x()] = [r, g, b];
        },
    )
    .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let l = read.layer_data;
    Ok(miprad::render::Image {
        width: l.size.width() as u32,
        height: l.size.height() as u32,
        radiance: l.channel_data.pixels.1,
    })
}

/// A solve, then its views, the difference and the report.
fn render_solved(args: &RenderArgs, cameras: Option<&[Camera]>) -> Result<()> {
    let prepared = args.saved.prepare(&args.solve, &args.scene)?;
    let scene = &prepared.scene;
    // The reference before the solve: whatever fails there fails before any output.
    let reference = match &args.reference.difference {
        Some(_) => Some(args.reference.solve(scene, &args.output)?),
        None => None,
    };
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let bar = progress_bar(prepared.settings.shots);
    let mut progress = shot_progress(&bar);

    let mut session = args.saved.start(&gpu, &prepared)?;
    args.solve.trace_session(&mut session);
    let mut renderer = Renderer::new(
        &gpu,
        scene,
        &session.solver.hierarchy,
        &args.image.for_render(),
    )?;
    let mut written = Vec::new();
    while !session.solver.done() {
        match session.step()? {
            Some(r) => progress(r),
            None => break,
        }
        let shots = session.solver.history.len();
        if let Some(k) = args.every.filter(|k| shots % k == 0) {
            // Pushing early changes no result: the shooter choice counts pending dI.
            let h = &mut session.solver.hierarchy;
            h.push_pull_all();
            renderer.set_ambient(args.image.ambient(scene, h));
            let img = renderer.render(scene, h)?;
            let path = numbered(&args.output, shots / k);
            write_image(&path, &img, args.image.exposure)?;
            written.push(path);
        }
    }
    drop(progress);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let solution = args.saved.capture(&session);
    args.solve.write_trace(&session, &gpu.name)?;
    let solved = session.finish()?;
    let (report, hierarchy) = (solved.report, solved.hierarchy);
    print_summary(&report);
    let ambient = args.image.ambient(scene, &hierarchy);
    renderer.set_ambient(ambient);
    for p in &written {
        println!("wrote {}", p.display());
    }
    let images = write_views(&gpu, &mut renderer, scene, &hierarchy, args, cameras)?;
    print_timing(&renderer, args);
    let difference = match &reference {
        Some(r) => Some(write_difference(
            &gpu,
            scene,
            &hierarchy,
            r,
            renderer.camera(),
            args,
        )?),
        None => None,
    };

    if let Some(path) = &args.solve.report {
        // The solve's report plus what the image shows, so a reader knows whether the unshot
        // power was added as ambient light.
        let mut json = serde_json::to_value(&report).context("report")?;
        let c = renderer.camera();
        let camera = |c: &Camera| {
            serde_json::json!({
                "eye": c.eye.to_array(),
                "target": c.target.to_array(),
                "up": c.up.to_array(),
                "fov_y_deg": c.fov_y_deg,
            })
        };
        if let Some(obj) = json.as_object_mut() {
            obj.insert(
                "render".into(),
                serde_json::json!({
                    "output": args.output.display().to_string(),
                    "every": args.every,
                    "images": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                    "views": images.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                    "camera_path": args.camera_path.as_ref().map(|p| p.display().to_string()),
                    "cameras": cameras.map(|cs| cs.iter().map(camera).collect::<Vec<_>>()),
                    "width": args.image.width,
                    "height": args.image.height,
                    "camera": camera(c),
                    "exposure_ev": args.image.exposure,
                    "tone_map": "srgb(clamp(radiance * 2^EV, 0, 1)), 8 bit (PNG only)",
                    "show_patches": args.image.show_patches,
                    "ambient": ambient,
                }),
            );
            if let (Some(d), Some(path)) = (&difference, &args.reference.difference) {
                let mut v = serde_json::to_value(d).context("report")?;
                if let Some(o) = v.as_object_mut() {
                    o.insert("image".into(), path.display().to_string().into());
                }
                obj.insert("difference".into(), v);
            }
        }
        let bytes = serde_json::to_vec_pretty(&json).context("report")?;
        write_atomic(path, &bytes)?;
        println!("report written to {}", path.display());
    }
    args.saved.save(solution)
}

/// `render --solution`: the saved solution's views, without solving.
fn render_saved(args: &RenderArgs, solution: &Path, cameras: Option<&[Camera]>) -> Result<()> {
    let (scene, hierarchy, _) = load_solution(solution, &args.scene)?;
    let reference = match &args.reference.difference {
        Some(_) => Some(args.reference.solve(&scene, &args.output)?),
        None => None,
    };
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let mut renderer = Renderer::new(&gpu, &scene, &hierarchy, &args.image.for_render())?;
    renderer.set_ambient(args.image.ambient(&scene, &hierarchy));
    write_views(&gpu, &mut renderer, &scene, &hierarchy, args, cameras)?;
    print_timing(&renderer, args);
    if let Some(r) = &reference {
        write_difference(&gpu, &scene, &hierarchy, r, renderer.camera(), args)?;
    }
    Ok(())
}

/// `render --reference`: the CPU reference's views (computed or loaded from its cache) through
/// the same renderer, without solving. Nothing is unshot, so no ambient term.
fn render_reference(args: &RenderArgs, cameras: Option<&[Camera]>) -> Result<()> {
    let (scene, _) = args.solve.load(&args.scene)?;
    let reference = args.reference.solve(&scene, &args.output)?;
    let hierarchy = difference::reference_hierarchy(&scene, &reference)?;
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let mut renderer = Renderer::new(&gpu, &scene, &hierarchy, &args.image.for_render())?;
    write_views(&gpu, &mut renderer, &scene, &hierarchy, args, cameras)?;
    print_timing(&renderer, args);
    Ok(())
}

/// Writes `--difference`: the false-colour difference of `hierarchy` (pushed) to `reference`
/// from `camera`, flat patches at exposure 0 with the colour bar below, and prints the measure
/// it shows.
fn write_difference(
    gpu: &Gpu,
    scene: &Scene,
    hierarchy: &Hierarchy,
    reference: &Reference,
    camera: &Camera,
    args: &RenderArgs,
) -> Result<Difference> {
    let Some(path) = &args.reference.difference else {
        bail!("no --difference image to write");
    };
    let scale = args
        .reference
        .difference_scale
        .unwrap_or(DEFAULT_FULL_SCALE);
    let (colours, d) = difference::difference(scene, reference, hierarchy, scale)?;
    let settings = RenderSettings {
        camera: Some(*camera),
        show_patches: true,
        ambient: None,
        // One sample a pixel: a pixel holds its patch's colour exactly.
        supersample: 1,
        ..args.image.for_render()
    };
    let img = render_image(gpu, scene, &colours, &settings)?;
    miprad::session::check_validation(gpu)?;
    write_image(path, &difference::with_colour_bar(&img, scale), 0.0)?;
    if let Some(csv) = &args.reference.patch_errors {
        let table = difference::patch_table(scene, reference, hierarchy);
        miprad::output::write_atomic(csv, table.as_bytes())?;
        println!("wrote {}", csv.display());
    }
    println!(
        "difference to the reference (level {}): RMS relative difference over lit patches {:.2} % \
         (max {:.1} %, dark area {:.1} % not counted; over all patches RMS {:.2} %); ours brighter \
         on {:.0} % of the lit area, darker on {:.0} %",
        d.reference_level,
        100.0 * d.lit.rms_rel_error,
        100.0 * d.lit.max_rel_error,
        100.0 * d.lit.dark_area_fraction,
        100.0 * d.all.rms_rel_error,
        100.0 * d.brighter_fraction,
        100.0 * d.darker_fraction
    );
    if reference.settings.paths > 0 {
        let noise = reference.own_error.lit.total;
        println!(
            "the path-traced reference's noise ({:.2} % RMS over lit patches) taken out in \
             quadrature: RMS relative difference over lit patches {:.2} %",
            100.0 * noise,
            100.0
                * (d.lit.rms_rel_error.powi(2) - noise * noise)
                    .max(0.0)
                    .sqrt()
        );
    }
    let means: Vec<String> = d
        .objects
        .iter()
        .map(|o| format!("{} {:+.1} %", o.name, 100.0 * o.relative()))
        .collect();
    let worst = d
        .objects
        .iter()
        .map(|o| o.relative().abs())
        .fold(0.0, f64::max);
    println!(
        "object means against the reference (channels summed; worst {:.1} %): {}",
        100.0 * worst,
        means.join(", ")
    );
    if let Some(paths) = args.reference.object_paths {
        print_path_traced(scene, &d, paths);
    }
    println!(
        "wrote {} (red: ours brighter, blue: darker, full colour at {:.0} %; grey: dark, not counted; bar below: -{:.0} % to +{:.0} %)",
        path.display(),
        100.0 * scale,
        100.0 * scale,
        100.0 * scale
    );
    Ok(d)
}

/// `--object-paths`: every object's mean in the solution and the reference against a path
/// tracer's, one line each.
fn print_path_traced(scene: &Scene, d: &Difference, paths: u64) {
    let t = std::time::Instant::now();
    let traced = reference::path::object_means(
        scene,
        &reference::path::PathSettings {
            paths_per_object: paths,
            seed: 1,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        },
    );
    println!(
        "path tracer: {paths} paths per object in {:.1} s; object means, channels summed, \
         relative to the path tracer (its standard error):",
        t.elapsed().as_secs_f64()
    );
    for o in &d.objects {
        let Some(p) = traced.iter().find(|p| p.name == o.name) else {
            continue;
        };
        let total: f64 = p.mean.iter().sum();
        let rel = |v: &[f64; 3]| {
            if total > 0.0 {
                100.0 * (v.iter().sum::<f64>() / total - 1.0)
            } else {
                0.0
            }
        };
        println!(
            "  {:<14} ours {:+6.2} %  reference {:+6.2} %  (path tracer {:.4}, +-{:.2} %)",
            o.name,
            rel(&o.solution),
            rel(&o.reference),
            total / 3.0,
            100.0 * p.relative_std_error
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn cam(x: f64, fov: f64) -> Camera {
        Camera {
            eye: DVec3::new(x, 1.0, 5.0),
            target: DVec3::new(0.0, 0.5, 0.0),
            up: DVec3::Y,
            fov_y_deg: fov,
        }
    }

    #[test]
    fn the_reference_excludes_what_shapes_or_stops_a_solve_but_the_cut() {
        for id in SHAPING.iter().chain(&NOT_WITH_SOLUTION) {
            assert_eq!(NOT_WITH_REFERENCE.contains(id), *id != "max_aspect", "{id}");
        }
        assert!(NOT_WITH_REFERENCE.contains(&"every") && NOT_WITH_REFERENCE.contains(&"solution"));
    }

    #[test]
    fn interpolation_runs_from_the_first_camera_to_the_last() {
        let keys = [cam(0.0, 30.0), cam(2.0, 40.0), cam(6.0, 40.0)];
        let f = interpolate(&keys, 5);
        assert_eq!(f.len(), 5);
        assert_eq!((f[0], f[2], f[4]), (keys[0], keys[1], keys[2]));
        assert_eq!((f[1].eye.x, f[1].fov_y_deg), (1.0, 35.0));
        assert_eq!(f[3].eye.x, 4.0);
        assert_eq!(interpolate(&keys[..1], 3), vec![keys[0]; 3]);
        assert_eq!(interpolate(&keys, 1), vec![keys[0]]);
    }

    #[test]
    fn camera_text_reads_back_as_the_same_camera() {
        let c = Camera {
            eye: DVec3::new(0.1 + 0.2, -1e-17, 278.0 / 3.0),
            target: DVec3::new(1.0 / 7.0, 0.0, -0.0),
            up: DVec3::new(0.0, 1.0, 1e-300),
            fov_y_deg: 39.30765,
        };
        assert_eq!(parse_camera(&camera_arg(&c)).unwrap(), c);
    }

    #[test]
    fn camera_path_files_skip_comments_and_name_bad_lines() {
        let dir = std::env::temp_dir().join(format!("miprad-camera-path-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("path.txt");
        std::fs::write(
            &p,
            "# orbit\n\n0,1,5, 0,0.5,0, 0,1,0, 40  # first\n2,1,5,0,0.5,0,0,1,0,40\n",
        )
        .unwrap();
        let c = read_camera_path(&p).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].eye, DVec3::new(0.0, 1.0, 5.0));
        std::fs::write(&p, "0,1,5,0,0.5,0,0,1,0,40\n1,2,3\n").unwrap();
        let e = read_camera_path(&p).unwrap_err().to_string();
        assert!(e.contains("path.txt:2:") && e.contains("10 numbers"), "{e}");
        std::fs::write(&p, "# nothing\n").unwrap();
        assert!(read_camera_path(&p)
            .unwrap_err()
            .to_string()
            .contains("no cameras"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
