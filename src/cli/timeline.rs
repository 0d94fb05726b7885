//! `miprad timeline TRACE.json -o OUT.svg [--shots A..B]`: the picture of a window of shots of a
//! `--trace` file ([`miprad::timeline`]). Needs no device.

use anyhow::Result;
use clap::Args;
use miprad::timeline::{self, DEFAULT_SHOTS};
use std::path::PathBuf;

fn shot_range(s: &str) -> std::result::Result<(usize, usize), String> {
    timeline::parse_shot_range(s)
}

#[derive(Args, Clone)]
pub(crate) struct TimelineArgs {
    /// A trace written by `solve`, `render` or `view` with `--trace FILE.json`.
    pub trace: PathBuf,
    /// Output: the picture (.svg).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[arg(long, value_name = "A..B", value_parser = shot_range, help = format!(
        "Shots A to B - 1 as the trace numbers them (from 0), clipped to the trace [default: {}..{}]",
        DEFAULT_SHOTS.0, DEFAULT_SHOTS.1))]
    pub shots: Option<(usize, usize)>,
}

pub(crate) fn timeline(args: &TimelineArgs) -> Result<()> {
    timeline::check_output(&args.output)?;
    let (first, end) = args.shots.unwrap_or(DEFAULT_SHOTS);
    let (first, end, shots) = timeline::write(&args.trace, &args.output, first, end)?;
    println!(
        "timeline of shots {first}..{end} (of {shots}) written to {}",
        args.output.display()
    );
    Ok(())
}
