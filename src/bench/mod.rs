//! The accuracy/speed sweep behind `miprad bench`: every configuration of form-factor
//! variant, hemicube resolution, LOD bias and edge-angle mode is solved on one device, and at
//! checkpoints (shot counts 1, 2, 4, ...) its error against the independent CPU reference
//! ([`crate::reference`]) is recorded against its cumulative solve time.
//!
//! Invariants of a measurement:
//! - `time_s` is the solver's own cumulative time
//!   ([`StageTimes::total`](crate::radiosity::solver::StageTimes::total)): shooter choice with its
//!   push-pull, hemicube render and readback, decode and update. The checkpoint's work (a
//!   push-pull of every polygon and the comparison) is not in it; the push-pull's cost, which a
//!   user who wants to see the solution at that point pays once, is recorded beside it as
//!   `finish_s`. Push-pull only moves pending `dI` into `B`/`dB`, so a checkpoint changes neither
//!   the solution nor the later shots.
//! - Each configuration gets a fresh [`Hierarchy`], hemicube pass and [`Solver`]; before its
//!   first shot one hemicube is rendered and discarded, because lavapipe compiles a pipeline's
//!   shaders on its first draw (several ms, which would otherwise land in shot 1's time).
//! - The solution is compared at the reference's level: for polygon `p` and a reference node at
//!   level `L`, the hierarchy's pulled `B` of that node when `L <= depth(p)`, else of its
//!   ancestor at `depth(p)` (a leaf of `p`, constant over the finer node).
//!
//! Two error measures, both area-weighted RMS and max of the channel-averaged relative error:
//! - **all patches** ([`reference::compare`], the primary measure): every reference patch counts.
//!   Where the reference is dark (its denominator floor is 1e-6 of the scene's mean) any light
//!   the solution puts there counts a relative error of up to ~1e6, so a few patches can
//!   dominate. In the Cornell box they are the floor patches whose centre lies under a block and
//!   the ceiling patches behind the light: the reference values each patch from a few points in
//!   it (all dark there), while the solution's pulled mean includes the lit part of the patch.
//! - **lit patches** ([`lit_error`]): the same over the reference patches whose radiosity is at
//!   least [`LIT_FRACTION`] of the scene's mean, with the excluded (dark) area reported.
//!
//! Outputs (all written with [`write_atomic`]): `results.csv` (one row per checkpoint),
//! `pareto.md` (the Pareto fronts in time and RMS error, plus the comparisons the paper's
//! claims need) and `error_vs_time.svg` (log-log, one colour per variant, a panel per measure).
//!
//! Module map:
//! - `sweep`: what to sweep ([`Config`], [`BenchSettings`]), one configuration's solve
//!   ([`measure`]) and the whole sweep with its outputs ([`run`]).
//! - `error`: the error measures ([`solution_error`], [`lit_error`], per patch [`patch_errors`]).
//! - `tables`: the Pareto fronts ([`pareto_front`]) and the text outputs: [`csv`], the Markdown
//!   tables ([`pareto_table`], [`comparisons`], [`markdown`]).
//! - `plot`: `error_vs_time.svg` ([`svg`]).
//! - `budget`: the error budget, each discretisation knob refined alone ([`budget()`],
//!   [`budget_table`]).

mod budget;
mod error;
mod plot;
mod sweep;
mod tables;

pub use budget::{budget, budget_table, check_repeats, observed_order, BudgetRow};
pub use error::{lit_error, patch_errors, solution_error, LitError, PatchError, LIT_FRACTION};
pub use plot::svg;
pub use sweep::{
    acos_name, measure, powers_of_two, run, BenchSettings, Config, QUICK_REFERENCE_PATHS,
    REFERENCE_NOISE, REFERENCE_PATCH_BUDGET, REFERENCE_PATHS,
};
pub use tables::{
    comparisons, csv, csv_field, markdown, pareto_front, pareto_table, reference_line, CSV_HEADER,
};

use crate::radiosity::hierarchy::Hierarchy;
use crate::reference::{ErrorStats, OwnError, ReferenceSettings, ReferenceStats};
#[cfg(doc)]
use crate::{output::write_atomic, radiosity::solver::Solver, reference};
use serde::Serialize;
use std::path::PathBuf;

/// Which error measure a table or plot uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Measure {
    /// [`reference::compare`] over every reference patch.
    All,
    /// [`lit_error`]: patches the reference lights at [`LIT_FRACTION`] of the mean or more.
    Lit,
}

impl Measure {
    pub const BOTH: [Measure; 2] = [Measure::Lit, Measure::All];

    pub fn title(self) -> &'static str {
        match self {
            Measure::All => "all reference patches",
            Measure::Lit => "lit reference patches",
        }
    }
}

/// The error of one configuration after `shots` shots.
#[derive(Clone, Debug, Serialize)]
pub struct Checkpoint {
    /// Index into [`BenchSummary::configs`].
    pub config: usize,
    pub shots: usize,
    /// Cumulative solve time, checkpoint work excluded (see the module doc).
    pub time_s: f64,
    pub unshot_fraction: f64,
    /// Over all patches ([`reference::compare`]).
    pub error: ErrorStats,
    /// Over the lit patches.
    pub lit: LitError,
    /// Seconds of this checkpoint's push-pull of every polygon (what `Solver::finish` adds).
    pub finish_s: f64,
}

impl Checkpoint {
    /// `(rms, max)` relative error under `m`.
    pub fn errors(&self, m: Measure) -> (f64, f64) {
        match m {
            Measure::All => (self.error.rms_rel_error, self.error.max_rel_error),
            Measure::Lit => (self.lit.rms_rel_error, self.lit.max_rel_error),
        }
    }

    pub fn rms(&self, m: Measure) -> f64 {
        self.errors(m).0
    }
}

/// The result of one configuration's solve.
pub struct Measured {
    /// In shot order; `config` is 0 (the caller renumbers).
    pub checkpoints: Vec<Checkpoint>,
    /// The final solution, pushed and pulled.
    pub hierarchy: Hierarchy,
}

/// The reference as the summary reports it.
#[derive(Clone, Debug, Serialize)]
pub struct ReferenceInfo {
    pub settings: ReferenceSettings,
    /// The reference's own total error estimate (area-weighted RMS relative, over all patches
    /// as [`reference::compare`] measures): `own_error.all.total`.
    pub error_estimate: f64,
    /// The reference's own error estimate in parts (Monte Carlo visibility, receiver
    /// quadrature, total), over all patches and over the lit ones.
    pub own_error: OwnError,
    pub stats: ReferenceStats,
    /// Seconds to compute or load it.
    pub time_s: f64,
}

/// Everything a sweep measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchSummary {
    pub device: String,
    pub scene: String,
    pub configs: Vec<Config>,
    /// All checkpoints, configuration by configuration, each in shot order.
    pub checkpoints: Vec<Checkpoint>,
    /// Indices into `checkpoints` of the Pareto front in (time, RMS error over all patches),
    /// by time.
    pub pareto: Vec<usize>,
    /// The same in (time, RMS error over lit patches).
    pub pareto_lit: Vec<usize>,
    pub reference: ReferenceInfo,
    /// Wall time of the sweep without the reference, seconds.
    pub sweep_s: f64,
    /// The files written.
    pub written: Vec<PathBuf>,
    /// `pareto.md`'s text.
    pub markdown: String,
}

impl BenchSummary {
    /// The last checkpoint of configuration `c`.
    pub fn last_of(&self, c: usize) -> Option<&Checkpoint> {
        self.checkpoints.iter().rev().find(|k| k.config == c)
    }

    /// The index of the configuration equal to `want`, if swept.
    pub fn find(&self, want: &Config) -> Option<usize> {
        self.configs.iter().position(|c| c == want)
    }

    /// The Pareto front under `m`.
    pub fn front(&self, m: Measure) -> &[usize] {
        match m {
            Measure::All => &self.pareto,
            Measure::Lit => &self.pareto_lit,
        }
    }

    /// The reference's own total error estimate under `m`.
    pub fn reference_estimate(&self, m: Measure) -> f64 {
        match m {
            Measure::All => self.reference.own_error.all.total,
            Measure::Lit => self.reference.own_error.lit.total,
        }
    }
}
