//! `error_vs_time.svg`.

use super::tables::{distinct, pct};
use super::{BenchSummary, Checkpoint, Measure, LIT_FRACTION};
use crate::radiosity::decode::Variant;
use crate::radiosity::formfactor::AcosMode;
use std::fmt::Write as _;

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn variant_colour(v: Variant) -> &'static str {
    match v {
        Variant::Hemicube => "#d62728",
        Variant::Analytic => "#ff7f0e",
        Variant::Hybrid => "#2ca02c",
        Variant::HybridClamp => "#1f77b4",
    }
}

/// Decade range `[lo, hi]` (exponents) covering the positive finite `values`, at least one
/// decade wide.
fn decades(values: impl Iterator<Item = f64>) -> (i32, i32) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0, 1);
    }
    let (a, mut b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    if b <= a {
        b = a + 1;
    }
    (a, b)
}

/// The configuration of each variant with the lowest final RMS error under `m`.
fn best_per_variant(s: &BenchSummary, m: Measure) -> Vec<(Variant, Option<usize>)> {
    distinct(s.configs.iter().map(|c| c.variant))
        .into_iter()
        .map(|v| {
            let b = (0..s.configs.len())
                .filter(|&c| s.configs[c].variant == v)
                .filter_map(|c| s.last_of(c).map(|k| (c, k.rms(m))))
                .filter(|(_, e)| e.is_finite())
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(c, _)| c);
            (v, b)
        })
        .collect()
}

/// One log-log panel at `(x_off, y_off)` of size `(pw, ph)`: axes with decade ticks, a faint
/// line per configuration, the best of each variant bold, the Pareto front dotted, the
/// reference's own error estimate dashed grey.
fn panel(o: &mut String, s: &BenchSummary, m: Measure, x_off: f64, y_off: f64, pw: f64, ph: f64) {
    let ok = |k: &&Checkpoint| {
        k.time_s > 0.0 && k.rms(m) > 0.0 && k.time_s.is_finite() && k.rms(m).is_finite()
    };
    let (x0, x1) = decades(s.checkpoints.iter().filter(ok).map(|k| k.time_s));
    let est = s.reference.error_estimate;
    let (y0, y1) = decades(
        s.checkpoints
            .iter()
            .filter(ok)
            .map(|k| k.rms(m))
            .chain((est > 0.0).then_some(est)),
    );
    let px = |t: f64| x_off + (t.log10() - f64::from(x0)) / f64::from(x1 - x0) * pw;
    let py = |e: f64| y_off + ph - (e.log10() - f64::from(y0)) / f64::from(y1 - y0) * ph;
    let (right, bottom) = (x_off + pw, y_off + ph);

    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="13">{}</text>"#,
        x_off + pw / 2.0,
        y_off - 8.0,
        m.title()
    );
    for (lo, hi, vertical_axis) in [(x0, x1, false), (y0, y1, true)] {
        for d in lo..=hi {
            for k in 1..10 {
                if d == hi && k > 1 {
                    break;
                }
                let v = f64::from(k) * 10f64.powi(d);
                let major = k == 1;
                let (grid, len) = if major {
                    ("#cccccc", 6.0)
                } else {
                    ("#eeeeee", 3.0)
                };
                if vertical_axis {
                    let y = py(v);
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x_off:.1}" y1="{y:.2}" x2="{right:.1}" y2="{y:.2}" stroke="{grid}"/>"#
                    );
                    let _ = writeln!(
                        o,
                        r#"<line x1="{:.1}" y1="{y:.2}" x2="{x_off:.1}" y2="{y:.2}" stroke="black"/>"#,
                        x_off - len
                    );
                    if major {
                        let _ = writeln!(
                            o,
                            r#"<text x="{:.1}" y="{:.2}" text-anchor="end">10<tspan dy="-5" font-size="9">{d}</tspan></text>"#,
                            x_off - 9.0,
                            y + 4.0
                        );
                    }
                } else {
                    let x = px(v);
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x:.2}" y1="{y_off:.1}" x2="{x:.2}" y2="{bottom:.1}" stroke="{grid}"/>"#
                    );
                    let _ = writeln!(
                        o,
                        r#"<line x1="{x:.2}" y1="{bottom:.1}" x2="{x:.2}" y2="{:.1}" stroke="black"/>"#,
                        bottom + len
                    );
                    if major {
                        let _ = writeln!(
                            o,
                            r#"<text x="{x:.2}" y="{:.1}" text-anchor="middle">10<tspan dy="-5" font-size="9">{d}</tspan></text>"#,
                            bottom + 22.0
                        );
                    }
                }
            }
        }
    }
    let _ = writeln!(
        o,
        r#"<rect x="{x_off:.1}" y="{y_off:.1}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="black"/>"#
    );
    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">solve time, s (cumulative; checkpoints excluded)</text>"#,
        x_off + pw / 2.0,
        bottom + 42.0
    );
    let (lx, ly) = (x_off - 52.0, y_off + ph / 2.0);
    let _ = writeln!(
        o,
        r#"<text x="{lx:.1}" y="{ly:.1}" text-anchor="middle" transform="rotate(-90 {lx:.1} {ly:.1})">RMS relative error</text>"#
    );

    let best = best_per_variant(s, m);
    let _ = writeln!(o, r#"<g fill="none">"#);
    for (c, cfg) in s.configs.iter().enumerate() {
        let pts: Vec<String> = s
            .checkpoints
            .iter()
            .filter(|k| k.config == c)
            .filter(ok)
            .map(|k| format!("{:.2},{:.2}", px(k.time_s), py(k.rms(m))))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let bold = best.iter().any(|(_, b)| *b == Some(c));
        let dash = if cfg.acos == AcosMode::Table {
            r#" stroke-dasharray="5 3""#
        } else {
            ""
        };
        let (width, opacity) = if bold { (2.5, 1.0) } else { (1.0, 0.3) };
        let _ = writeln!(
            o,
            r#"<polyline points="{}" stroke="{}" stroke-width="{width}" stroke-opacity="{opacity}"{dash}><title>{}</title></polyline>"#,
            pts.join(" "),
            variant_colour(cfg.variant),
            xml_escape(&cfg.label())
        );
    }
    let front: Vec<String> = s
        .front(m)
        .iter()
        .map(|&i| &s.checkpoints[i])
        .filter(ok)
        .map(|k| format!("{:.2},{:.2}", px(k.time_s), py(k.rms(m))))
        .collect();
    if !front.is_empty() {
        let _ = writeln!(
            o,
            r#"<polyline points="{}" stroke="black" stroke-width="1.2" stroke-dasharray="1 3"/>"#,
            front.join(" ")
        );
    }
    let _ = writeln!(o, "</g>");
    for &(v, b) in &best {
        let Some(c) = b else { continue };
        for k in s.checkpoints.iter().filter(|k| k.config == c).filter(ok) {
            let _ = writeln!(
                o,
                r#"<circle cx="{:.2}" cy="{:.2}" r="2.5" fill="{}"/>"#,
                px(k.time_s),
                py(k.rms(m)),
                variant_colour(v)
            );
        }
    }
    if est > 0.0 {
        let y = py(est);
        let _ = writeln!(
            o,
            r##"<line x1="{x_off:.1}" y1="{y:.2}" x2="{right:.1}" y2="{y:.2}" stroke="#777777" stroke-dasharray="6 4"/>"##
        );
        let _ = writeln!(
            o,
            r##"<text x="{:.1}" y="{:.2}" text-anchor="end" fill="#555555" font-size="11">reference's own error estimate</text>"##,
            right - 4.0,
            y - 4.0
        );
    }
}

/// `error_vs_time.svg`: RMS error against time, log-log, a panel per [`Measure`]. Every
/// configuration is a faint line in its variant's colour (dashed with the acos table); the
/// configuration of each variant with the lowest final error is bold with markers; the Pareto
/// front is a black dotted line; the reference's own error estimate a grey dashed line.
pub fn svg(s: &BenchSummary) -> String {
    let (pw, ph) = (470.0, 400.0);
    let (left, gap, top, bottom, legend) = (80.0, 90.0, 64.0, 70.0, 250.0);
    let w = left + 2.0 * pw + gap + legend;
    let h = top + ph + bottom;
    let mut o = String::new();
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        o,
        r#"<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>"#
    );
    let _ = writeln!(
        o,
        r#"<text x="{:.1}" y="24" text-anchor="middle" font-size="15">{}: RMS relative error against solve time ({})</text>"#,
        left + pw + gap / 2.0,
        xml_escape(&s.scene),
        xml_escape(&s.device)
    );
    for (i, m) in Measure::BOTH.into_iter().enumerate() {
        panel(&mut o, s, m, left + i as f64 * (pw + gap), top, pw, ph);
    }

    // Legend; "best" names the lit panel's choice.
    let lx = left + 2.0 * pw + gap + 24.0;
    let mut ly = top + 10.0;
    for (v, b) in best_per_variant(s, Measure::Lit) {
        let _ = writeln!(
            o,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="2.5"/>"#,
            lx + 26.0,
            variant_colour(v)
        );
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            lx + 32.0,
            ly + 4.0,
            v.name()
        );
        if let Some(c) = b {
            let cfg = &s.configs[c];
            let _ = writeln!(
                o,
                r##"<text x="{:.1}" y="{:.1}" font-size="10" fill="#555555">bold (lit): R {}, bias {}{}</text>"##,
                lx + 32.0,
                ly + 17.0,
                cfg.max_res,
                cfg.lod_bias,
                if cfg.acos == AcosMode::Table {
                    ", table"
                } else {
                    ""
                }
            );
        }
        ly += 36.0;
    }
    let notes = [
        (
            r##"stroke="#888888" stroke-opacity="0.5""##,
            "faint: other R and LOD bias",
        ),
        (
            r##"stroke="#888888" stroke-dasharray="5 3""##,
            "dashed: acos table",
        ),
        (
            r#"stroke="black" stroke-dasharray="1 3""#,
            "dotted: Pareto front",
        ),
        (
            r##"stroke="#777777" stroke-dasharray="6 4""##,
            "reference's error estimate",
        ),
    ];
    for (style, text) in notes {
        let _ = writeln!(
            o,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" {style} stroke-width="1.5"/>"#,
            lx + 26.0
        );
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{:.1}" font-size="11">{text}</text>"#,
            lx + 32.0,
            ly + 4.0
        );
        ly += 20.0;
    }
    let _ = writeln!(
        o,
        r##"<text x="{lx:.1}" y="{:.1}" font-size="10" fill="#555555">lit: reference at least {} of the mean</text>"##,
        ly + 8.0,
        pct(LIT_FRACTION)
    );
    o.push_str("</svg>\n");
    o
}
