//! The command line: `miprad solve | render | view | export | bench | timeline | info | devices`, one file per
//! subcommand, the options they share in [`args`]. The parser owns the flag names; the library
//! owns the defaults and returns typed setting errors, which [`flag`] names by their flag.
//! Every failure ends as one `error: ...` line on stderr and exit code 1.

mod args;
mod bench;
mod export;
mod info;
mod render;
mod solve;
mod timeline;
mod view;

use anyhow::Result;
use clap::{Parser, Subcommand};
use miprad::Setting;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "miprad",
    version,
    about = "Hierarchical progressive radiosity with mipmapped ID textures and analytic form factors on Vulkan"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve a scene and print the timing table; optionally write a JSON report and save the
    /// solution, or resume a saved one.
    Solve {
        /// The scene (.obj with its .mtl; an optional STEM.camera beside it).
        scene: PathBuf,
        #[command(flatten)]
        solve: args::SolveArgs,
        #[command(flatten)]
        saved: solve::SolutionArgs,
    },
    /// Solve (or load a saved solution), then render camera views to EXR (linear radiance) or
    /// PNG (sRGB).
    Render(Box<render::RenderArgs>),
    /// A window showing the solution update shot by shot (or a saved solution).
    View(view::ViewArgs),
    /// Write a saved solution's mesh as glTF 2.0 binary with per-vertex radiance.
    Export(export::ExportArgs),
    /// Sweep the variants and settings, recording error against run time.
    Bench(bench::BenchArgs),
    /// Draw a window of shots of a `--trace` file as an SVG timeline: CPU and GPU tracks, each
    /// stage in its colour.
    Timeline(timeline::TimelineArgs),
    /// Load a scene, validate it, and print what was found and which device would be used.
    Info {
        scene: PathBuf,
        #[command(flatten)]
        device: args::DeviceArgs,
    },
    /// List the Vulkan devices.
    Devices,
}

/// The flag that sets `setting` (the library's field name where no flag sets it).
pub(crate) fn flag(setting: Setting) -> String {
    let f = match setting {
        Setting::MaxRes => "--hemicube",
        Setting::MinRes => "--hemicube-min",
        Setting::LodBias => "--lod-bias",
        Setting::NearReceiver => "--near-receiver",
        Setting::Until => "--until",
        Setting::Tolerance => "--tolerance",
        Setting::Shots => "--shots",
        Setting::Acceleration => "--accel",
        Setting::PatchSize => "--patch-size",
        Setting::MaxLevel => "--max-level",
        Setting::MaxAspect => "--max-aspect",
        Setting::ShooterSize => "--shooter-size",
        Setting::StrongFraction => "--strong-shooter",
        Setting::NearFraction => "--near-shooter",
        Setting::RefineLinks => "--refine-links",
        Setting::RefineStrong => "--refine-strong",
        Setting::Batch => "--batch",
        Setting::Camera => "--camera",
        Setting::ImageSize => "--width/--height",
        Setting::Exposure => "--exposure",
        Setting::ReferenceLevel => "--reference-level",
        Setting::ReferenceRays => "--reference-rays",
        Setting::ReferencePaths => "--reference-paths",
        Setting::ReferenceNoise => "--reference-noise",
        Setting::BenchMaxShots => "--max-shots",
        Setting::BudgetRepeats => "--repeats",
        Setting::DifferenceScale => "--difference-scale",
        Setting::MinPowerFraction
        | Setting::Ambient
        | Setting::ReferenceTolerance
        | Setting::BenchSweep => return setting.name().to_string(),
    };
    f.to_string()
}

/// One cause of an error as the user reads it: setting errors name the flag.
fn describe(cause: &(dyn std::error::Error + 'static)) -> String {
    match cause.downcast_ref::<miprad::Error>() {
        Some(miprad::Error::Setting { setting, msg }) => {
            format!("invalid setting {}: {msg}", flag(*setting))
        }
        _ => cause.to_string(),
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Solve {
            scene,
            solve,
            saved,
        } => solve::solve(&scene, &solve, &saved),
        Command::Info { scene, device } => info::info(&scene, &device),
        Command::Render(a) => render::render(&a),
        Command::View(a) => view::view(&a),
        Command::Export(a) => export::export(&a),
        Command::Bench(a) => bench::bench(&a),
        Command::Timeline(a) => timeline::timeline(&a),
        Command::Devices => {
            for d in miprad::vk::context::list_devices()? {
                println!("{d}");
            }
            Ok(())
        }
    }
}

/// Parses the command line, runs it, and prints any failure as one line.
pub(crate) fn main() -> ExitCode {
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
            // A first line ending in ':' lists on the indented lines after it (the arguments
            // required but not given): they join it.
            let text = e.to_string();
            let mut lines = text.lines();
            let mut first = lines
                .next()
                .unwrap_or("invalid command line")
                .trim_start_matches("error: ")
                .to_string();
            if first.ends_with(':') {
                for l in lines.take_while(|l| l.starts_with(' ')) {
                    first.push(' ');
                    first.push_str(l.trim());
                }
            }
            eprintln!("error: {first}");
            return ExitCode::FAILURE;
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes, skipping a cause its parent already spells out.
            let mut line = String::new();
            for cause in e.chain().map(describe) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_parser_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn setting_errors_name_the_flag() {
        let e = anyhow::Error::new(miprad::Error::setting(Setting::MinRes, "too big"));
        assert_eq!(
            describe(e.chain().next().unwrap()),
            "invalid setting --hemicube-min: too big"
        );
        // Every flag named exists on some subcommand.
        let cmd = Cli::command();
        let longs: Vec<String> = cmd
            .get_subcommands()
            .flat_map(|s| {
                s.get_arguments()
                    .filter_map(|a| a.get_long())
                    .map(|l| format!("--{l}"))
                    .collect::<Vec<_>>()
            })
            .collect();
        for s in [
            Setting::MaxRes,
            Setting::MinRes,
            Setting::LodBias,
            Setting::NearReceiver,
            Setting::Until,
            Setting::Tolerance,
            Setting::Shots,
            Setting::Acceleration,
            Setting::PatchSize,
            Setting::MaxLevel,
            Setting::MaxAspect,
            Setting::ShooterSize,
            Setting::StrongFraction,
            Setting::Camera,
            Setting::Exposure,
            Setting::ReferenceLevel,
            Setting::ReferenceRays,
            Setting::BenchMaxShots,
            Setting::BudgetRepeats,
            Setting::DifferenceScale,
        ] {
            let f = flag(s);
            assert!(
                longs.contains(&f),
                "{s:?} maps to {f}, which no subcommand has"
            );
        }
    }

    /// The README's command-line tour, per subcommand: the long options it names
    /// (`[solve options]` standing for those of `solve`).
    fn readme_options() -> std::collections::BTreeMap<String, std::collections::BTreeSet<String>> {
        let readme = include_str!("../../README.md");
        let start = readme
            .find("## Command line")
            .expect("a Command line section");
        let mut out = std::collections::BTreeMap::new();
        let mut current: Option<String> = None;
        for line in readme[start..].lines().skip(1) {
            if line.starts_with("## ") {
                break;
            }
            let Some(body) = line.strip_prefix("    ") else {
                current = None;
                continue;
            };
            let body = body.trim_start();
            if let Some(rest) = body.strip_prefix("miprad ") {
                let name = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                out.entry(name.clone())
                    .or_insert_with(std::collections::BTreeSet::new);
                current = Some(name);
            }
            let Some(name) = &current else { continue };
            let mut words: Vec<String> = body
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
                .filter(|w| w.starts_with("--") && w.len() > 2)
                .map(str::to_string)
                .collect();
            if body.contains("[solve options]") {
                words.extend(out.get("solve").cloned().unwrap_or_default());
            }
            out.get_mut(name).unwrap().extend(words);
        }
        out
    }

    #[test]
    fn the_readme_tour_lists_exactly_the_options_of_each_subcommand() {
        let readme = readme_options();
        let cmd = Cli::command();
        let mut names = Vec::new();
        for sub in cmd.get_subcommands() {
            let name = sub.get_name().to_string();
            if name == "help" {
                continue;
            }
            let clap: std::collections::BTreeSet<String> = sub
                .get_arguments()
                .filter_map(|a| a.get_long())
                .filter(|l| *l != "help" && *l != "version")
                .map(|l| format!("--{l}"))
                .collect();
            let documented = readme
                .get(&name)
                .unwrap_or_else(|| panic!("README tour lacks `miprad {name}`"));
            assert_eq!(
                documented, &clap,
                "`miprad {name}`: README (left) vs --help (right)"
            );
            names.push(name);
        }
        assert_eq!(
            readme.len(),
            names.len(),
            "README names subcommands clap lacks: {readme:?}"
        );
    }
}
