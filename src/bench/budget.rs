//! The error budget behind `miprad bench --budget`: where a solve's error lives. The default
//! settings are solved once, then each discretisation knob is moved alone, finer (and one step
//! coarser, to see the trend), the others at their defaults, every solve to the same stop; each
//! row records the error against the reference ([`super::error::solution_error`], [`super::error::lit_error`]), the time
//! and the shots. For each knob the observed order between successive halvings is
//! `log2(e(h) / e(h / 2))`: about 1 or 2 while that source dominates, about 0 once another
//! source (or the reference's own error) is the floor.
//!
//! One solve's error carries the noise of its shot order: a small change anywhere (the LOD bias
//! moved by 0.01) reorders the shots and moves the error by up to a point in a furnished room.
//! With `repeats` above 1 each row is the mean of that many solves, the first at the row's
//! settings and the others with the LOD bias moved by [`REPEAT_NUDGE`] times -1, +1, -2, +2,
//! ..., and its spread (largest less smallest lit error) is reported beside it.
//!
//! The knobs: the shooter size (`--shooter-size`, how finely an area light or a bright wall is
//! shot), the receiver patch size (`--patch-size`, the leaves), the hemicube resolution
//! (`--hemicube` with `--hemicube-min` at a quarter of it, as the defaults are), the smallest
//! resolution alone (`--hemicube-min`, the weak shots' R), the LOD bias (`--lod-bias`, the
//! level at which receivers are linked: lower is finer) and the near-receiver fraction
//! (`--near-receiver`, how fine receivers close to a shooter are linked: lower is finer).

use super::sweep::measure;
use crate::error::{Error, Result, Setting};
use crate::radiosity::solver::SolveSettings;
use crate::reference::Reference;
use crate::scene::Scene;
use crate::vk::Gpu;
use serde::Serialize;
use std::fmt::Write as _;

/// One solve of the budget.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BudgetRow {
    /// The knob's CLI name (`default` for the default row).
    pub knob: &'static str,
    /// The knob's value, as the CLI takes it.
    pub value: f64,
    /// Halvings finer than the default (negative: coarser).
    pub step: i32,
    pub shots: usize,
    pub time_s: f64,
    pub unshot_fraction: f64,
    /// RMS relative error over every reference patch.
    pub rms_all: f64,
    /// RMS and largest relative error over the lit reference patches.
    pub rms_lit: f64,
    pub max_lit: f64,
    /// Solves behind the row, and the largest less the smallest of their lit RMS errors (0 for
    /// one solve). The other fields are their means (`max_lit` their largest).
    pub repeats: usize,
    pub lit_spread: f64,
}

/// The LOD-bias step between a row's repeated solves: small enough to leave the
/// discretisation as it is, large enough to change some pixels' levels and so the shot order.
pub const REPEAT_NUDGE: f32 = 0.01;

/// The most solves a row may average (`--repeats`).
pub const MAX_REPEATS: usize = 9;

/// `repeats` is 1 to `MAX_REPEATS`.
pub fn check_repeats(repeats: usize) -> Result<()> {
    if (1..=MAX_REPEATS).contains(&repeats) {
        return Ok(());
    }
    Err(Error::Setting {
        setting: Setting::BudgetRepeats,
        msg: format!("must be 1 to {MAX_REPEATS}, got {repeats}"),
    })
}

/// The LOD-bias offset of a row's `j`-th solve: 0, then -1, +1, -2, +2, ... nudges.
pub fn repeat_offset(j: usize) -> f32 {
    let k = j.div_ceil(2) as f32;
    if j % 2 == 1 {
        -k * REPEAT_NUDGE
    } else {
        k * REPEAT_NUDGE
    }
}

/// A knob: its CLI name, its default value in `base`, and how a value is applied. `finer`
/// multiplies the value for one step finer (1/2 for sizes, 2 for the resolution, -0.5 added
/// for the bias).
struct Knob {
    name: &'static str,
    get: fn(&SolveSettings) -> f64,
    set: fn(&mut SolveSettings, f64),
    step: fn(f64, i32) -> f64,
}

fn halve(v: f64, steps: i32) -> f64 {
    v * 0.5f64.powi(steps)
}

fn knobs() -> [Knob; 6] {
    [
        Knob {
            name: "--shooter-size",
            get: |s| s.hierarchy.shooter_size,
            set: |s, v| s.hierarchy.shooter_size = v,
            step: halve,
        },
        Knob {
            name: "--patch-size",
            get: |s| s.hierarchy.patch_size,
            set: |s, v| s.hierarchy.patch_size = v,
            step: halve,
        },
        Knob {
            name: "--hemicube",
            get: |s| f64::from(s.max_res),
            set: |s, v| {
                s.max_res = v as u32;
                s.min_res = ((v as u32 / 4).max(8) & !1).min(s.max_res);
            },
            step: |v, steps| v * 2f64.powi(steps),
        },
        Knob {
            name: "--hemicube-min",
            get: |s| f64::from(s.min_res),
            set: |s, v| s.min_res = (v as u32 & !1).clamp(8, s.max_res),
            step: |v, steps| v * 2f64.powi(steps),
        },
        Knob {
            name: "--lod-bias",
            get: |s| f64::from(s.lod_bias),
            set: |s, v| s.lod_bias = v as f32,
            step: |v, steps| v - 0.5 * f64::from(steps),
        },
        Knob {
            name: "--near-receiver",
            get: |s| f64::from(s.near_receiver),
            set: |s, v| s.near_receiver = v as f32,
            step: halve,
        },
    ]
}

/// Solves `base` and each knob moved `steps` (e.g. `[-1, 1, 2]`) halvings from its default, to
/// unshot `until` of the emitted power or `max_shots`, and measures each against `reference`;
/// `repeats` solves a row (the module doc), 1 to `MAX_REPEATS`. `progress(done, total)`
/// after each solve.
#[allow(clippy::too_many_arguments)]
pub fn budget(
    gpu: &Gpu,
    scene: &Scene,
    base: &SolveSettings,
    reference: &Reference,
    steps: &[i32],
    until: f64,
    max_shots: usize,
    repeats: usize,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<BudgetRow>> {
    check_repeats(repeats)?;
    let mut plan: Vec<(&'static str, f64, i32, SolveSettings)> =
        vec![("default", 0.0, 0, base.clone())];
    for k in knobs() {
        let default = (k.get)(base);
        for &st in steps {
            let value = (k.step)(default, st);
            let mut s = base.clone();
            (k.set)(&mut s, value);
            if s.validate().is_ok() {
                plan.push((k.name, value, st, s));
            }
        }
    }
    let total = plan.len() * repeats;
    let mut rows = Vec::with_capacity(plan.len());
    let mut done = 0;
    for (knob, value, step, s) in plan {
        let mut solves = Vec::with_capacity(repeats);
        for j in 0..repeats {
            let mut s = s.clone();
            s.lod_bias += repeat_offset(j);
            let m = measure(gpu, scene, &s, reference, &[max_shots], until, true)?;
            // `measure` always records where the solve stopped.
            if let Some(last) = m.checkpoints.last() {
                solves.push(BudgetRow {
                    knob,
                    value,
                    step,
                    shots: last.shots,
                    time_s: last.time_s,
                    unshot_fraction: last.unshot_fraction,
                    rms_all: last.error.rms_rel_error,
                    rms_lit: last.lit.rms_rel_error,
                    max_lit: last.lit.max_rel_error,
                    repeats: 1,
                    lit_spread: 0.0,
                });
            }
            done += 1;
            progress(done, total);
        }
        if let Some(row) = mean_row(&solves) {
            rows.push(row);
        }
    }
    Ok(rows)
}

/// The mean of one row's solves (`max_lit` their largest, `lit_spread` their lit errors'
/// range); `None` for none.
fn mean_row(solves: &[BudgetRow]) -> Option<BudgetRow> {
    let first = solves.first()?;
    let n = solves.len() as f64;
    let mean = |f: fn(&BudgetRow) -> f64| solves.iter().map(f).sum::<f64>() / n;
    let (lo, hi) = solves
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(r.rms_lit), hi.max(r.rms_lit))
        });
    Some(BudgetRow {
        shots: (solves.iter().map(|r| r.shots).sum::<usize>() as f64 / n).round() as usize,
        time_s: mean(|r| r.time_s),
        unshot_fraction: mean(|r| r.unshot_fraction),
        rms_all: mean(|r| r.rms_all),
        rms_lit: mean(|r| r.rms_lit),
        max_lit: solves.iter().map(|r| r.max_lit).fold(0.0, f64::max),
        repeats: solves.len(),
        lit_spread: hi - lo,
        ..first.clone()
    })
}

/// `log2(e_coarse / e_fine)`: the observed order of one halving (NaN where undefined).
pub fn observed_order(e_coarse: f64, e_fine: f64) -> f64 {
    if e_coarse > 0.0 && e_fine > 0.0 {
        (e_coarse / e_fine).log2()
    } else {
        f64::NAN
    }
}

/// The budget as a Markdown table, knob by knob from coarse to fine with the default row in
/// each, and the observed order of the lit error for each step towards finer.
/// "spread" is a repeated row's range of lit errors in points (`-` for one solve).
/// `reference_error` is the reference's own error estimate over the lit patches: a path-traced
/// reference's noise, which adds to every row's lit RMS in quadrature; the column "lit, less
/// noise" takes it out again, and the order is of that column.
pub fn budget_table(rows: &[BudgetRow], reference_error: f64) -> String {
    let mut out = String::new();
    let less_noise = |rms: f64| {
        (rms * rms - reference_error * reference_error)
            .max(0.0)
            .sqrt()
    };
    // The range of a repeated row's lit errors, in points.
    let spread = |r: &BudgetRow| {
        if r.repeats > 1 {
            format!("{:.2}", 100.0 * r.lit_spread)
        } else {
            "-".to_string()
        }
    };
    let default = rows.iter().find(|r| r.knob == "default");
    let _ = writeln!(
        out,
        "| knob | value | shots | time s | RMS lit | lit, less noise | spread | max lit | RMS all | order (lit) |"
    );
    let _ = writeln!(
        out,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    if let Some(d) = default {
        let _ = writeln!(
            out,
            "| defaults | - | {} | {:.1} | {:.2} % | {:.2} % | {} | {:.0} % | {:.2} % | - |",
            d.shots,
            d.time_s,
            100.0 * d.rms_lit,
            100.0 * less_noise(d.rms_lit),
            spread(d),
            100.0 * d.max_lit,
            100.0 * d.rms_all
        );
    }
    let mut names: Vec<&str> = Vec::new();
    for r in rows {
        if r.knob != "default" && !names.contains(&r.knob) {
            names.push(r.knob);
        }
    }
    for name in names {
        let mut chain: Vec<&BudgetRow> = rows.iter().filter(|r| r.knob == name).collect();
        if let Some(d) = default {
            chain.push(d);
        }
        chain.sort_by_key(|r| r.step);
        for (i, r) in chain.iter().enumerate() {
            let order = if i > 0 {
                let o = observed_order(less_noise(chain[i - 1].rms_lit), less_noise(r.rms_lit));
                if o.is_finite() {
                    format!("{o:.2}")
                } else {
                    "-".into()
                }
            } else {
                "-".into()
            };
            let value = if r.knob == "default" {
                "(default)".to_string()
            } else {
                format!("{:.4}", r.value)
            };
            let _ = writeln!(
                out,
                "| {name} | {value} | {} | {:.1} | {:.2} % | {:.2} % | {} | {:.0} % | {:.2} % | {order} |",
                r.shots,
                r.time_s,
                100.0 * r.rms_lit,
                100.0 * less_noise(r.rms_lit),
                spread(r),
                100.0 * r.max_lit,
                100.0 * r.rms_all
            );
        }
    }
    let _ = writeln!(
        out,
        "\nThe reference's own error estimate over the lit patches: {:.2} % RMS (for a \
         path-traced reference its noise, which \"lit, less noise\" takes out in quadrature).",
        100.0 * reference_error
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(knob: &'static str, step: i32, rms_lit: f64) -> BudgetRow {
        BudgetRow {
            knob,
            value: 1.0,
            step,
            shots: 1,
            time_s: 1.0,
            unshot_fraction: 0.0,
            rms_all: rms_lit,
            rms_lit,
            max_lit: rms_lit,
            repeats: 1,
            lit_spread: 0.0,
        }
    }

    #[test]
    fn repeated_solves_move_the_lod_bias_by_nudges_either_way() {
        let offsets: Vec<f32> = (0..5).map(repeat_offset).collect();
        let n = REPEAT_NUDGE;
        assert_eq!(offsets, vec![0.0, -n, n, -2.0 * n, 2.0 * n]);
    }

    #[test]
    fn a_repeated_row_is_the_mean_of_its_solves_with_their_spread() {
        let solves = [
            row("default", 0, 0.04),
            row("default", 0, 0.06),
            row("default", 0, 0.08),
        ];
        let mut solves = solves.to_vec();
        solves[2].shots = 4;
        let m = mean_row(&solves).unwrap();
        assert!((m.rms_lit - 0.06).abs() < 1e-15, "{}", m.rms_lit);
        assert!((m.lit_spread - 0.04).abs() < 1e-15, "{}", m.lit_spread);
        assert_eq!((m.repeats, m.shots, m.max_lit), (3, 2, 0.08));
        assert!(mean_row(&[]).is_none());
        let t = budget_table(&[m], 0.0);
        assert!(t.contains("| 6.00 % | 6.00 % | 4.00 | 8 % |"), "{t}");
        let one = budget_table(&[row("default", 0, 0.05)], 0.0);
        assert!(one.contains("| 5.00 % | 5.00 % | - | 5 % |"), "{one}");
    }

    #[test]
    fn the_order_of_a_halving_is_the_log2_of_the_error_ratio() {
        assert_eq!(observed_order(0.08, 0.02), 2.0);
        assert_eq!(observed_order(0.04, 0.04), 0.0);
        assert!(observed_order(0.0, 0.01).is_nan());
    }

    #[test]
    fn the_table_orders_each_knob_coarse_to_fine_around_the_default() {
        let rows = vec![
            row("default", 0, 0.10),
            row("--shooter-size", 1, 0.05),
            row("--shooter-size", -1, 0.20),
            row("--shooter-size", 2, 0.025),
        ];
        let t = budget_table(&rows, 0.0);
        let lines: Vec<&str> = t.lines().filter(|l| l.starts_with("| --shooter")).collect();
        assert_eq!(lines.len(), 4);
        // coarse (20 %), default (10 %, order 1), finer (5 %, 1), finer (2.5 %, 1).
        assert!(lines[0].contains("20.00 %") && lines[0].ends_with("| - |"));
        assert!(lines[1].contains("(default)") && lines[1].ends_with("| 1.00 |"));
        assert!(lines[2].contains("5.00 %") && lines[2].ends_with("| 1.00 |"));
        assert!(lines[3].contains("2.50 %") && lines[3].ends_with("| 1.00 |"));
        assert!(t.contains("0.00 % RMS"));
        assert!(lines[1].contains("| 10.00 % | 10.00 % |"), "{}", lines[1]);
        let noisy = budget_table(&[row("default", 0, 0.05)], 0.03);
        assert!(noisy.contains("| 5.00 % | 4.00 % |"), "{noisy}");
    }
}
