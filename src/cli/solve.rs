//! `miprad solve SCENE.obj`: solve, print the timing table and per-object radiosity, and
//! optionally write the JSON report and the solution file (`--save`); `--resume` continues a
//! saved solve. Also the saving and resuming that `render` and `view` share, and the loading
//! of a saved solution for the commands that render one without solving.

use super::args::{print_summary, progress_bar, shot_progress, SolveArgs};
use anyhow::Result;
use clap::Args;
use miprad::output::check_writable;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;
use miprad::solution::Solution;
use miprad::vk::Gpu;
use std::path::{Path, PathBuf};

/// The [`SolveArgs`] that shape a solve (everything but its stop, its report and the
/// device): a resumed solve keeps the saved ones, so they cannot be given with `--resume`,
/// and a saved solution is rendered as it is, so they cannot be given with `--solution`.
/// Clap ids, which are the field names.
pub(crate) const SHAPING: [&str; 25] = [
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
    "max_aspect",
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
];

/// What `--solution` (render, view, export) excludes besides [`SHAPING`]: the stop, the
/// report, and saving or resuming a solve.
pub(crate) const NOT_WITH_SOLUTION: [&str; 7] = [
    "shots",
    "until",
    "tolerance",
    "report",
    "trace",
    "save",
    "resume",
];

/// Saving a solve and resuming one (`solve`, `render`, `view`).
#[derive(Args, Clone, Default)]
pub(crate) struct SolutionArgs {
    /// Write the solve's state to this solution file (.mrad, docs/solution-format.md) for
    /// `render --solution`, `view --solution`, `export` and `--resume`.
    #[arg(long, value_name = "SOLUTION.mrad")]
    pub save: Option<PathBuf>,
    /// Continue the solve saved in this solution file with its settings (only the stops
    /// --shots, --until and --tolerance may be given; shots already taken count towards
    /// --shots).
    #[arg(long, value_name = "SOLUTION.mrad", conflicts_with_all = SHAPING)]
    pub resume: Option<PathBuf>,
}

/// A scene ready to solve: cut, with its settings, and the solution it resumes.
pub(crate) struct Prepared {
    pub scene: Scene,
    pub settings: SolveSettings,
    pub resume: Option<Solution>,
}

impl SolutionArgs {
    /// Checks the `--save` path, then loads the scene with the settings of the command line,
    /// or with `--resume`: reads the solution, takes its settings with the command line's
    /// stop, cuts the scene with them and checks it is the solution's scene.
    pub(crate) fn prepare(&self, solve: &SolveArgs, scene_path: &Path) -> Result<Prepared> {
        if let Some(p) = &self.save {
            check_writable(p)?;
        }
        let Some(path) = &self.resume else {
            let (scene, settings) = solve.load(scene_path)?;
            return Ok(Prepared {
                scene,
                settings,
                resume: None,
            });
        };
        let solution = Solution::read(path)?;
        let raw = super::args::load(scene_path)?;
        let mut settings = solution.settings.clone();
        settings.shots = solve.shots;
        settings.until = solve.until;
        settings.tolerance = solve.tolerance;
        settings.validate()?;
        let scene = miprad::session::mesh(&raw, &settings);
        solution.check_scene(&scene).map_err(|e| e.at(path))?;
        println!(
            "resuming {} after {} shots (unshot fraction {:.5}, {})",
            path.display(),
            solution.shots(),
            solution.unshot_fraction,
            miprad::solution::describe_stop(solution.stop)
        );
        Ok(Prepared {
            scene,
            settings,
            resume: Some(solution),
        })
    }

    /// The session of `prepared` on `gpu`, holding the resumed state if any.
    pub(crate) fn start<'s>(&self, gpu: &Gpu, prepared: &'s Prepared) -> Result<Session<'s>> {
        let mut session = Session::new(gpu, &prepared.scene, &prepared.settings)?;
        if let (Some(solution), Some(path)) = (&prepared.resume, &self.resume) {
            session.restore(solution).map_err(|e| e.at(path))?;
        }
        Ok(session)
    }

    /// Writes `solution` to the `--save` path, if one was given.
    pub(crate) fn save(&self, solution: Option<Solution>) -> Result<()> {
        if let (Some(path), Some(s)) = (&self.save, solution) {
            s.write(path)?;
            println!(
                "solution written to {} ({} shots, unshot fraction {:.5}, {})",
                path.display(),
                s.shots(),
                s.unshot_fraction,
                miprad::solution::describe_stop(s.stop)
            );
        }
        Ok(())
    }

    /// The session's state when `--save` was given (before its final push-pull).
    pub(crate) fn capture(&self, session: &Session) -> Option<Solution> {
        self.save.as_ref().map(|_| session.solution())
    }
}

/// A saved solution ready to render: the scene (read from `scene_path`, cut with the
/// solution's settings and checked against its fingerprints), its hierarchies pushed, and the
/// solution.
pub(crate) fn load_solution(
    solution: &Path,
    scene_path: &Path,
) -> Result<(Scene, Hierarchy, Solution)> {
    let saved = Solution::read(solution)?;
    let raw = super::args::load(scene_path)?;
    let scene = miprad::session::mesh(&raw, &saved.settings);
    let mut hierarchy = saved
        .restore_hierarchy(&scene)
        .map_err(|e| e.at(solution))?;
    hierarchy.push_pull_all();
    println!(
        "solution {}: {} shots, unshot fraction {:.5}, {}",
        solution.display(),
        saved.shots(),
        saved.unshot_fraction,
        miprad::solution::describe_stop(saved.stop)
    );
    Ok((scene, hierarchy, saved))
}

pub(crate) fn solve(scene_path: &Path, args: &SolveArgs, saved: &SolutionArgs) -> Result<()> {
    args.check_outputs()?;
    let prepared = saved.prepare(args, scene_path)?;
    let gpu = miprad::session::open_gpu(&args.device.desc())?;
    let bar = progress_bar(prepared.settings.shots);
    let mut session = saved.start(&gpu, &prepared)?;
    args.trace_session(&mut session);
    session.run(shot_progress(&bar))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    args.write_trace(&session, &gpu.name)?;
    let solution = saved.capture(&session);
    let solved = session.finish()?;
    let report = &solved.report;
    print_summary(report);
    if let Some(path) = &args.report {
        report.write(path)?;
        println!("report written to {}", path.display());
    }
    saved.save(solution)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::Cli;
    use clap::{CommandFactory, Parser};

    /// Every option of `miprad solve` is either in [`SHAPING`] or one a resume may change (the
    /// stop, the report, the device, saving): a new option must say which, or `--resume` would
    /// take it silently.
    #[test]
    fn every_solve_option_is_classified_for_resume() {
        let cli = Cli::command();
        let solve = cli.find_subcommand("solve").expect("a solve subcommand");
        let free = [
            "scene",
            "shots",
            "until",
            "tolerance",
            "report",
            "trace",
            "validate",
            "device",
            "save",
            "resume",
        ];
        for a in solve.get_arguments() {
            let id = a.get_id().as_str();
            assert!(
                id == "help" || SHAPING.contains(&id) || free.contains(&id),
                "solve option {id} is neither in SHAPING nor one a resume may change"
            );
        }
        for id in SHAPING.iter().chain(&NOT_WITH_SOLUTION) {
            assert!(
                solve.get_arguments().any(|a| a.get_id() == *id),
                "{id} is no solve option"
            );
        }
    }

    #[test]
    fn resume_refuses_the_options_that_shape_the_solve() {
        let parse = |extra: &[&str]| {
            let base = ["miprad", "solve", "x.obj", "--resume", "a.mrad"];
            Cli::try_parse_from(base.iter().chain(extra)).map(|_| ())
        };
        assert!(parse(&["--shots", "9", "--until", "0.1", "--save", "b.mrad"]).is_ok());
        for extra in [
            &["--relax"][..],
            &["--patch-size", "0.1"],
            &["--ff", "hemicube"],
            &["--no-leave-out"],
        ] {
            let e = parse(extra).expect_err("refused");
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::ArgumentConflict,
                "{extra:?}"
            );
        }
    }
}
