//! The Pareto fronts and the text outputs: `results.csv` and the Markdown of `pareto.md`.

use super::{acos_name, BenchSummary, Checkpoint, Config, Measure, LIT_FRACTION};
use crate::radiosity::decode::Variant;
use crate::radiosity::formfactor::AcosMode;
use std::fmt::Write as _;

/// Indices of the checkpoints that no other checkpoint beats in both time and RMS error under
/// `m` (of equal ones the first), ordered by time.
pub fn pareto_front(points: &[Checkpoint], m: Measure) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].time_s.is_finite() && points[i].rms(m).is_finite())
        .collect();
    order.sort_by(|&a, &b| {
        points[a]
            .time_s
            .total_cmp(&points[b].time_s)
            .then(points[a].rms(m).total_cmp(&points[b].rms(m)))
    });
    let mut best = f64::INFINITY;
    let mut out = Vec::new();
    for i in order {
        let e = points[i].rms(m);
        if e < best {
            best = e;
            out.push(i);
        }
    }
    out
}

/// A CSV field: quoted (quotes doubled) when it holds a comma, a quote or a line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The header of `results.csv`: the core columns first (configuration, shots, time, errors over
/// all patches, unshot power, worst object), then the extras.
pub const CSV_HEADER: &str = "variant,hemicube_res,lod_bias,acos,shots,time_s,rms_rel_error,\
max_rel_error,unshot_fraction,worst_object,worst_object_rel_error,lit_rms_rel_error,\
lit_max_rel_error,dark_area_fraction,hemicube_min_res,finish_s,paper_shooters,refine_links";

/// `results.csv`: one row per checkpoint.
pub fn csv(s: &BenchSummary) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for k in &s.checkpoints {
        let c = &s.configs[k.config];
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.variant.name(),
            c.max_res,
            c.lod_bias,
            acos_name(c.acos),
            k.shots,
            k.time_s,
            k.error.rms_rel_error,
            k.error.max_rel_error,
            k.unshot_fraction,
            csv_field(&k.error.worst_object.0),
            k.error.worst_object.1,
            k.lit.rms_rel_error,
            k.lit.max_rel_error,
            k.lit.dark_area_fraction,
            c.min_res,
            k.finish_s,
            u8::from(c.paper_shooters),
            c.refine_links
        );
    }
    out
}

/// A relative error as a percentage with three significant digits.
pub(super) fn pct(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let p = 100.0 * x;
    if p >= 100.0 {
        format!("{p:.0} %")
    } else if p >= 10.0 {
        format!("{p:.1} %")
    } else {
        format!("{p:.2} %")
    }
}

fn ratio(a: f64, b: f64) -> String {
    if b > 0.0 && a.is_finite() && b.is_finite() {
        format!("{:.2}", a / b)
    } else {
        "-".into()
    }
}

/// The one-line description of the reference.
pub fn reference_line(s: &BenchSummary) -> String {
    let r = &s.reference;
    let (all, lit) = (&r.own_error.all, &r.own_error.lit);
    if r.settings.paths > 0 {
        return format!(
            "reference: {} ({} patches), {:.1} s; own error estimate (its Monte Carlo noise, RMS) \
             over all patches {}, over lit patches {}",
            r.settings.describe(),
            r.stats.patches,
            r.time_s,
            pct(all.total),
            pct(lit.total),
        );
    }
    format!(
        "reference: level {} ({} patches), {}x{} receiver points, {} rays per occludable pair, \
         residual {:.1e}, {:.1} s; own error estimate (RMS) over all patches {} (visibility {}, \
         quadrature {}), over lit patches {} (visibility {}, quadrature {})",
        r.settings.level,
        r.stats.patches,
        r.settings.receiver_points.max(1),
        r.settings.receiver_points.max(1),
        r.stats.rays_per_pair,
        r.stats.residual_ratio,
        r.time_s,
        pct(all.total),
        pct(all.visibility),
        pct(all.quadrature),
        pct(lit.total),
        pct(lit.visibility),
        pct(lit.quadrature),
    )
}

/// The dark area the lit measure leaves out (the same at every checkpoint).
fn dark_area(s: &BenchSummary) -> f64 {
    s.checkpoints
        .first()
        .map_or(0.0, |k| k.lit.dark_area_fraction)
}

/// The Pareto table under `m` (Markdown).
pub fn pareto_table(s: &BenchSummary, m: Measure) -> String {
    let mut out = String::from(
        "| variant | R | min R | LOD bias | acos | shooters | refined links | shots | time s | \
         RMS rel. error | max rel. error | unshot |\n\
         | --- | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for &i in s.front(m) {
        let k = &s.checkpoints[i];
        let c = &s.configs[k.config];
        let (rms, max) = k.errors(m);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.4} | {} | {} | {:.1e} |",
            c.variant.name(),
            c.max_res,
            c.min_res,
            c.lod_bias,
            acos_name(c.acos),
            if c.paper_shooters { "paper" } else { "default" },
            c.refine_links,
            k.shots,
            k.time_s,
            pct(rms),
            pct(max),
            k.unshot_fraction
        );
    }
    out
}

/// Distinct values in first-seen order.
pub(super) fn distinct<T: PartialEq + Copy>(it: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = Vec::new();
    for x in it {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The comparisons the paper's claims need, at the final checkpoint of each configuration
/// (every configuration runs to the same stop), under `m`.
pub fn comparisons(s: &BenchSummary, m: Measure) -> String {
    let mut out = String::new();
    let last = |c: &Config| s.find(c).and_then(|i| s.last_of(i));
    let cell = |c: &Config| match last(c) {
        Some(k) => format!("{} ({:.2} s, {})", pct(k.rms(m)), k.time_s, k.shots),
        None => "-".into(),
    };
    let res = distinct(s.configs.iter().map(|c| c.max_res));
    let bias = distinct(s.configs.iter().map(|c| c.lod_bias));
    let variants = distinct(s.configs.iter().map(|c| c.variant));
    let exact = |v, r, b| Config::new(v, r, b, AcosMode::Exact);

    let _ = writeln!(
        out,
        "### Variants at equal resolution and bias: final RMS / max error over {} (exact angles)\n",
        m.title()
    );
    out.push_str("| R | LOD bias |");
    for v in &variants {
        let _ = write!(out, " {} |", v.name());
    }
    out.push_str(" hybrid-clamp / hemicube, RMS | max |\n| ---: | ---: |");
    for _ in &variants {
        out.push_str(" ---: |");
    }
    out.push_str(" ---: | ---: |\n");
    for &r in &res {
        for &b in &bias {
            let _ = write!(out, "| {r} | {b} |");
            for &v in &variants {
                let cell = last(&exact(v, r, b)).map_or("-".into(), |k| {
                    let (rms, max) = k.errors(m);
                    format!("{} / {}", pct(rms), pct(max))
                });
                let _ = write!(out, " {cell} |");
            }
            let hc = last(&exact(Variant::HybridClamp, r, b)).map(|k| k.errors(m));
            let h = last(&exact(Variant::Hemicube, r, b)).map(|k| k.errors(m));
            let (q_rms, q_max) = match (hc, h) {
                (Some(a), Some(b)) => (ratio(a.0, b.0), ratio(a.1, b.1)),
                _ => ("-".into(), "-".into()),
            };
            let _ = writeln!(out, " {q_rms} | {q_max} |");
        }
    }

    let _ = write!(
        out,
        "\n### LOD bias: final RMS error over {} (solve time s, shots; exact angles)\n\n\
         | variant | R |",
        m.title()
    );
    for b in &bias {
        let _ = write!(out, " bias {b} |");
    }
    out.push_str("\n| --- | ---: |");
    for _ in &bias {
        out.push_str(" ---: |");
    }
    out.push('\n');
    for &v in &variants {
        for &r in &res {
            let _ = write!(out, "| {} | {r} |", v.name());
            for &b in &bias {
                let _ = write!(out, " {} |", cell(&exact(v, r, b)));
            }
            out.push('\n');
        }
    }

    let tables: Vec<&Config> = s
        .configs
        .iter()
        .filter(|c| c.acos == AcosMode::Table)
        .collect();
    if !tables.is_empty() {
        let _ = write!(
            out,
            "\n### The acos table's cost: final errors over {}, table against exact\n\n\
             | variant | R | LOD bias | RMS exact | RMS table | ratio | max exact | max table |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
            m.title()
        );
        for t in tables {
            let e = Config {
                acos: AcosMode::Exact,
                ..*t
            };
            if let (Some(kt), Some(ke)) = (last(t), last(&e)) {
                let ((rt, mt), (re, me)) = (kt.errors(m), ke.errors(m));
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    t.variant.name(),
                    t.max_res,
                    t.lod_bias,
                    pct(re),
                    pct(rt),
                    ratio(rt, re),
                    pct(me),
                    pct(mt)
                );
            }
        }
    }
    out
}

/// `pareto.md`.
pub fn markdown(s: &BenchSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Error against time: {}\n", s.scene);
    let _ = writeln!(
        out,
        "Device: {}. {} configurations, {} checkpoints, sweep {:.1} s (reference not included).\n",
        s.device,
        s.configs.len(),
        s.checkpoints.len(),
        s.sweep_s
    );
    let _ = writeln!(out, "{}.\n", reference_line(s));
    let min_all = s
        .checkpoints
        .iter()
        .map(|k| k.rms(Measure::All))
        .fold(f64::INFINITY, f64::min);
    let min_lit = s
        .checkpoints
        .iter()
        .map(|k| k.rms(Measure::Lit))
        .fold(f64::INFINITY, f64::min);
    let (est_all, est_lit) = (
        s.reference_estimate(Measure::All),
        s.reference_estimate(Measure::Lit),
    );
    if min_all.is_finite() && est_all > 0.0 && est_lit > 0.0 {
        let _ = writeln!(
            out,
            "The smallest RMS errors measured, {} over all patches and {} over the lit ones, \
             are {:.1} and {:.1} times the reference's own estimate there.\n",
            pct(min_all),
            pct(min_lit),
            min_all / est_all,
            min_lit / est_lit
        );
    }
    let _ = writeln!(
        out,
        "Time is the solver's cumulative time (shooter choice and its push-pull, hemicube render \
         and readback, decode, update); each checkpoint's push-pull of every polygon is excluded \
         (it is `finish_s` in results.csv). Errors are relative, channels averaged, area-weighted \
         over the reference's patches: *all* patches as `reference::compare` measures, and the \
         *lit* ones, whose reference radiosity is at least {} of the scene's mean ({} of the \
         area is dark and left out there). Over all patches, patches the reference leaves dark \
         while the solution's patch mean is lit count relative errors up to 1e6 and can dominate \
         (in the Cornell box: floor patches under a block, the ceiling behind the light, which \
         a solution lights where it links coarser than the contact line).\n",
        pct(LIT_FRACTION),
        pct(dark_area(s))
    );
    for m in Measure::BOTH {
        let _ = writeln!(
            out,
            "## Pareto front (time, RMS error over {})\n",
            m.title()
        );
        out.push_str(&pareto_table(s, m));
        out.push('\n');
    }
    for m in Measure::BOTH {
        let _ = writeln!(out, "## Comparisons over {}\n", m.title());
        out.push_str(&comparisons(s, m));
        out.push('\n');
    }
    out
}
