//! `miprad render`: solve (or load a saved solution, `--solution`), then render a camera view
//! to EXR (linear radiance) or PNG (sRGB), optionally every K shots as the solution converges,
//! or one image per camera of a camera path (`--camera-path`, `--frames`). The device, atlas
//! and renderer are made once for all images.

use super::args::{parse_camera, print_summary, progress_bar, shot_progress, ImageArgs, SolveArgs};
use super::solve::{load_solution, SolutionArgs, NOT_WITH_SOLUTION, SHAPING};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use miprad::output::write_atomic;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::render::{camera_frame, check_output_path, write_image, Renderer};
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
    let cameras = cameras(args)?;
    if let Some(solution) = &args.solution {
        return render_saved(args, solution, cameras.as_deref());
    }
    let prepared = args.saved.prepare(&args.solve, &args.scene)?;
    let scene = &prepared.scene;
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let bar = progress_bar(prepared.settings.shots);
    let mut progress = shot_progress(&bar);

    let mut session = args.saved.start(&gpu, &prepared)?;
    args.solve.trace_session(&mut session);
    let mut renderer = Renderer::new(
        &gpu,
        scene,
        &session.solver.hierarchy,
        &args.image.render_settings(),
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
    let images = write_views(
        &gpu,
        &mut renderer,
        scene,
        &hierarchy,
        args,
        cameras.as_deref(),
    )?;
    print_timing(&renderer, args);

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
                    "cameras": cameras.as_deref().map(|cs| cs.iter().map(camera).collect::<Vec<_>>()),
                    "width": args.image.width,
                    "height": args.image.height,
                    "camera": camera(c),
                    "exposure_ev": args.image.exposure,
                    "tone_map": "srgb(clamp(radiance * 2^EV, 0, 1)), 8 bit (PNG only)",
                    "show_patches": args.image.show_patches,
                    "ambient": ambient,
                }),
            );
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
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let mut renderer = Renderer::new(&gpu, &scene, &hierarchy, &args.image.render_settings())?;
    renderer.set_ambient(args.image.ambient(&scene, &hierarchy));
    write_views(&gpu, &mut renderer, &scene, &hierarchy, args, cameras)?;
    print_timing(&renderer, args);
    Ok(())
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
