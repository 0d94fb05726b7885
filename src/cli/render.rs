//! `miprad render`: solve, then render a camera view to EXR (linear radiance) or PNG (sRGB),
//! optionally every K shots as the solution converges.

use super::args::{print_summary, progress_bar, shot_progress, ImageArgs, SolveArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use miprad::output::{check_writable, write_atomic};
use miprad::render::{check_output_path, write_image, Renderer};
use miprad::session::Session;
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
    pub image: ImageArgs,
    /// Also write OUT-0001.EXT, OUT-0002.EXT, ... every K shots.
    #[arg(long)]
    pub every: Option<usize>,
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

pub(crate) fn render(args: &RenderArgs) -> Result<()> {
    check_output_path(&args.output)?;
    if let Some(r) = &args.solve.report {
        check_writable(r)?;
    }
    if args.every == Some(0) {
        bail!("invalid setting --every: must be at least 1");
    }
    if !args.image.exposure.is_finite() {
        bail!(
            "invalid setting --exposure: {} must be finite",
            args.image.exposure
        );
    }
    let (scene, settings) = args.solve.load(&args.scene)?;
    let gpu = miprad::session::open_gpu(&args.solve.device.desc())?;
    let bar = progress_bar(settings.shots);
    let mut progress = shot_progress(&bar);

    let mut session = Session::new(&gpu, &scene, &settings)?;
    let mut renderer = Renderer::new(&gpu, &scene, &session.solver.hierarchy, &args.image.render_settings())?;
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
            renderer.set_ambient(args.image.ambient(&scene, h));
            let img = renderer.render(&scene, h)?;
            let path = numbered(&args.output, shots / k);
            write_image(&path, &img, args.image.exposure)?;
            written.push(path);
        }
    }
    drop(progress);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let solved = session.finish()?;
    let (report, hierarchy) = (solved.report, solved.hierarchy);
    print_summary(&report);
    let ambient = args.image.ambient(&scene, &hierarchy);
    renderer.set_ambient(ambient);
    let img = renderer.render(&scene, &hierarchy)?;
    let t = renderer.timing();
    println!(
        "image {}x{}: GPU upload {:.3} ms, raster {:.3} ms, readback {:.3} ms",
        args.image.width,
        args.image.height,
        1e3 * t.upload_s,
        1e3 * t.raster_s,
        1e3 * t.readback_s
    );
    miprad::session::check_validation(&gpu)?;
    write_image(&args.output, &img, args.image.exposure)?;
    for p in &written {
        println!("wrote {}", p.display());
    }
    println!("wrote {}", args.output.display());

    if let Some(path) = &args.solve.report {
        // The solve's report plus what the image shows, so a reader knows whether the unshot
        // power was added as ambient light.
        let mut json = serde_json::to_value(&report).context("report")?;
        let c = renderer.camera();
        if let Some(obj) = json.as_object_mut() {
            obj.insert(
                "render".into(),
                serde_json::json!({
                    "output": args.output.display().to_string(),
                    "every": args.every,
                    "images": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                    "width": args.image.width,
                    "height": args.image.height,
                    "camera": {
                        "eye": c.eye.to_array(),
                        "target": c.target.to_array(),
                        "up": c.up.to_array(),
                        "fov_y_deg": c.fov_y_deg,
                    },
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
    Ok(())
}
