//! `miprad solve SCENE.obj`: solve, print the timing table and per-object radiosity, and
//! optionally write the JSON report.

use super::args::{print_summary, progress_bar, shot_progress, SolveArgs};
use anyhow::Result;
use miprad::output::check_writable;
use std::path::Path;

pub(crate) fn solve(scene_path: &Path, args: &SolveArgs) -> Result<()> {
    if let Some(r) = &args.report {
        check_writable(r)?;
    }
    let (scene, settings) = args.load(scene_path)?;
    let gpu = miprad::session::open_gpu(&args.device.desc())?;
    let bar = progress_bar(settings.shots);
    let solved = miprad::session::solve(&gpu, &scene, &settings, shot_progress(&bar))?;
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
