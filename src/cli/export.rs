//! `miprad export SCENE.obj --solution SOLUTION.mrad -o OUT.glb`: a saved solution's mesh as
//! glTF 2.0 binary, one mesh per object, per-vertex radiance ([`miprad::export`]). Needs no
//! device.

use anyhow::{bail, Result};
use clap::Args;
use miprad::export::{check_export_path, write_glb};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub(crate) struct ExportArgs {
    /// The scene (.obj) the solution was solved for.
    pub scene: PathBuf,
    /// The solution file (from `solve --save`).
    #[arg(long, value_name = "SOLUTION.mrad")]
    pub solution: PathBuf,
    /// Output: glTF 2.0 binary (.glb).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// COLOR_0 is the radiance times 2^EV clamped to [0, 1] (glTF colours must be); the
    /// _RADIANCE attribute holds it unscaled and unclamped.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f64,
}

pub(crate) fn export(args: &ExportArgs) -> Result<()> {
    check_export_path(&args.output)?;
    if !args.exposure.is_finite() {
        bail!(
            "invalid setting --exposure: {} must be finite",
            args.exposure
        );
    }
    let (scene, hierarchy, _) = super::solve::load_solution(&args.solution, &args.scene)?;
    let stats = write_glb(&args.output, &scene, &hierarchy, args.exposure)?;
    println!(
        "wrote {}: {} meshes, {} vertices, {} triangles ({} vertices' COLOR_0 clamped to 1)",
        args.output.display(),
        stats.meshes,
        stats.vertices,
        stats.triangles,
        stats.clamped
    );
    Ok(())
}
