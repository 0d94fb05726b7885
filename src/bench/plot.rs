//! `error_vs_time.svg`, drawn with `plotters`' SVG backend. Text goes out as SVG `<text>` in a
//! generic `sans-serif` family that the viewer resolves; the backend only estimates text sizes
//! for the layout, so no font is read here.

use super::tables::{distinct, pct};
use super::{BenchSummary, Checkpoint, Config, Measure, LIT_FRACTION};
use crate::error::{Error, Result};
use crate::radiosity::decode::Variant;
use crate::radiosity::formfactor::AcosMode;
use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Drawn = std::result::Result<(), DrawingAreaErrorKind<std::io::Error>>;

/// The whole picture and the legend column on its right, pixels.
const SIZE: (u32, u32) = (1360, 540);
const LEGEND_WIDTH: u32 = 260;
const FONT: &str = "sans-serif";
// Font sizes as plotters counts them; its SVG backend writes `font-size` as size / 1.24.
const TITLE_SIZE: f64 = 19.0;
const CAPTION_SIZE: f64 = 17.0;
const TEXT_SIZE: f64 = 15.0;
const SMALL_SIZE: f64 = 13.0;

const GRID: RGBColor = RGBColor(0xcc, 0xcc, 0xcc);
const GRID_LIGHT: RGBColor = RGBColor(0xee, 0xee, 0xee);
const ESTIMATE: RGBColor = RGBColor(0x77, 0x77, 0x77);
const NOTE: RGBColor = RGBColor(0x55, 0x55, 0x55);
const NEUTRAL: RGBColor = RGBColor(0x88, 0x88, 0x88);
/// Dash and gap lengths, pixels: the acos table's lines, the Pareto front (dotted), the
/// reference's error estimate.
const TABLE_DASH: (u32, u32) = (5, 3);
const FRONT_DASH: (u32, u32) = (2, 3);
const ESTIMATE_DASH: (u32, u32) = (6, 4);

/// A legend row for a line style: dash and gap (`None`: solid), the stroke, the text.
type StyleNote = (Option<(u32, u32)>, ShapeStyle, &'static str);

fn variant_colour(v: Variant) -> RGBColor {
    match v {
        Variant::Hemicube => RGBColor(0xd6, 0x27, 0x28),
        Variant::Analytic => RGBColor(0xff, 0x7f, 0x0e),
        Variant::Hybrid => RGBColor(0x2c, 0xa0, 0x2c),
        Variant::HybridClamp => RGBColor(0x1f, 0x77, 0xb4),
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

/// `10^d` as a tick label, the exponent in superscript digits: `10⁻³`.
fn decade_label(v: f64) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let d = v.log10().round() as i32;
    let mut out = String::from(if d < 0 { "10⁻" } else { "10" });
    for c in d.unsigned_abs().to_string().bytes() {
        out.push(DIGITS[usize::from(c - b'0')]);
    }
    out
}

/// A log axis over decades `lo..=hi`: labelled grid lines at the decades, light ones at 2..9
/// times each.
fn log_axis((lo, hi): (i32, i32)) -> WithKeyPoints<LogCoord<f64>> {
    let decade = |d: i32| 10f64.powi(d);
    (decade(lo)..decade(hi))
        .log_scale()
        .with_key_points((lo..=hi).map(decade).collect())
        .with_light_points(
            (lo..hi).flat_map(move |d| (2..10).map(move |k| f64::from(k) * decade(d))),
        )
}

/// A text style of `size` in `colour`, anchored at `pos`.
fn text(size: f64, colour: RGBColor, h: HPos, v: VPos) -> TextStyle<'static> {
    (FONT, size).into_font().color(&colour).pos(Pos::new(h, v))
}

/// One log-log panel: a faint line per configuration (dashed with the acos table), the best of
/// each variant bold with markers, the Pareto front dotted, the reference's own error estimate
/// dashed grey.
fn panel(area: &Area, s: &BenchSummary, m: Measure) -> Drawn {
    let ok = |k: &&Checkpoint| {
        k.time_s > 0.0 && k.rms(m) > 0.0 && k.time_s.is_finite() && k.rms(m).is_finite()
    };
    let x = decades(s.checkpoints.iter().filter(ok).map(|k| k.time_s));
    let est = s.reference_estimate(m);
    let y = decades(
        s.checkpoints
            .iter()
            .filter(ok)
            .map(|k| k.rms(m))
            .chain((est > 0.0).then_some(est)),
    );
    let mut chart = ChartBuilder::on(area)
        .caption(m.title(), (FONT, CAPTION_SIZE))
        .margin(12)
        .margin_right(24)
        .x_label_area_size(58)
        .y_label_area_size(72)
        .build_cartesian_2d(log_axis(x), log_axis(y))?;
    chart
        .configure_mesh()
        .bold_line_style(GRID)
        .light_line_style(GRID_LIGHT)
        .axis_style(BLACK)
        .label_style((FONT, TEXT_SIZE))
        .axis_desc_style((FONT, TEXT_SIZE))
        .x_label_formatter(&|v| decade_label(*v))
        .y_label_formatter(&|v| decade_label(*v))
        .x_desc("solve time, s (cumulative; checkpoints excluded)")
        .y_desc("RMS relative error")
        .draw()?;

    let best = best_per_variant(s, m);
    let is_best = |c: usize| best.iter().any(|(_, b)| *b == Some(c));
    // Configuration `c`'s checkpoints as (time, error) points.
    let points_of = |c: usize| -> Vec<(f64, f64)> {
        s.checkpoints
            .iter()
            .filter(|k| k.config == c)
            .filter(ok)
            .map(|k| (k.time_s, k.rms(m)))
            .collect()
    };
    // The faint lines first, so that the bold ones lie on top.
    for bold in [false, true] {
        for (c, cfg) in s.configs.iter().enumerate() {
            if is_best(c) != bold {
                continue;
            }
            let points = points_of(c);
            let colour = variant_colour(cfg.variant);
            let style = if bold {
                colour.stroke_width(3)
            } else {
                colour.mix(0.3).stroke_width(1)
            };
            if cfg.acos == AcosMode::Table {
                chart.draw_series(DashedLineSeries::new(
                    points.clone(),
                    TABLE_DASH.0,
                    TABLE_DASH.1,
                    style,
                ))?;
            } else {
                chart.draw_series(LineSeries::new(points.clone(), style))?;
            }
            if bold {
                chart.draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 3, colour.filled())),
                )?;
            }
        }
    }
    let front: Vec<(f64, f64)> = s
        .front(m)
        .iter()
        .map(|&i| &s.checkpoints[i])
        .filter(ok)
        .map(|k| (k.time_s, k.rms(m)))
        .collect();
    chart.draw_series(DashedLineSeries::new(
        front,
        FRONT_DASH.0,
        FRONT_DASH.1,
        BLACK.stroke_width(2),
    ))?;
    // The solver's defaults: every checkpoint a black square, the last one named.
    if let Some(c) = s.find(&Config::defaults()) {
        let points = points_of(c);
        chart.draw_series(points.iter().map(|&p| {
            EmptyElement::at(p) + Rectangle::new([(-4, -4), (4, 4)], BLACK.stroke_width(2))
        }))?;
        if let Some(&last) = points.last() {
            chart.draw_series(std::iter::once(
                EmptyElement::at(last)
                    + Text::new(
                        "defaults",
                        (6, -6),
                        text(SMALL_SIZE, BLACK, HPos::Left, VPos::Bottom),
                    ),
            ))?;
        }
    }
    if est > 0.0 {
        let (left, right) = (10f64.powi(x.0), 10f64.powi(x.1));
        chart.draw_series(DashedLineSeries::new(
            [(left, est), (right, est)],
            ESTIMATE_DASH.0,
            ESTIMATE_DASH.1,
            ESTIMATE.stroke_width(1),
        ))?;
        chart.draw_series(std::iter::once(
            EmptyElement::at((right, est))
                + Text::new(
                    "reference's own error estimate",
                    (-4, -4),
                    text(SMALL_SIZE, NOTE, HPos::Right, VPos::Bottom),
                ),
        ))?;
    }
    Ok(())
}

/// The legend column: a line per variant with the configuration drawn bold in the lit panel,
/// then the line styles.
fn legend(area: &Area, s: &BenchSummary) -> Drawn {
    let (x, sample) = (16, 30);
    let label = |size, colour| text(size, colour, HPos::Left, VPos::Center);
    let mut y = 64;
    for (v, b) in best_per_variant(s, Measure::Lit) {
        let colour = variant_colour(v);
        area.draw(&PathElement::new(
            [(x, y), (x + sample, y)],
            colour.stroke_width(3),
        ))?;
        area.draw(&Text::new(
            v.name(),
            (x + sample + 8, y),
            label(TEXT_SIZE, BLACK),
        ))?;
        if let Some(c) = b {
            let cfg = &s.configs[c];
            let what = format!(
                "bold (lit): R {}, bias {}{}",
                cfg.max_res,
                cfg.lod_bias,
                if cfg.acos == AcosMode::Table {
                    ", table"
                } else {
                    ""
                }
            );
            area.draw(&Text::new(
                what,
                (x + sample + 8, y + 16),
                label(SMALL_SIZE, NOTE),
            ))?;
        }
        y += 40;
    }
    let notes: [StyleNote; 4] = [
        (
            None,
            NEUTRAL.mix(0.5).stroke_width(2),
            "faint: other R and LOD bias",
        ),
        (
            Some(TABLE_DASH),
            NEUTRAL.stroke_width(2),
            "dashed: acos table",
        ),
        (
            Some(FRONT_DASH),
            BLACK.stroke_width(2),
            "dotted: Pareto front",
        ),
        (
            Some(ESTIMATE_DASH),
            ESTIMATE.stroke_width(1),
            "reference's error estimate",
        ),
    ];
    for (dash, style, note) in notes {
        let line = [(x, y), (x + sample, y)];
        match dash {
            Some((d, gap)) => area.draw(&DashedPathElement::new(line, d, gap, style))?,
            None => area.draw(&PathElement::new(line, style))?,
        }
        area.draw(&Text::new(
            note,
            (x + sample + 8, y),
            label(SMALL_SIZE, BLACK),
        ))?;
        y += 22;
    }
    y += 8;
    area.draw(&Text::new(
        format!("lit: reference at least {} of the mean", pct(LIT_FRACTION)),
        (x, y),
        label(SMALL_SIZE, NOTE),
    ))?;
    Ok(())
}

fn draw(s: &BenchSummary, out: &mut String) -> Drawn {
    let root = SVGBackend::with_string(out, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "{}: RMS relative error against solve time ({})",
            s.scene, s.device
        ),
        (FONT, TITLE_SIZE),
    )?;
    let (plots, key) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
    for (area, m) in plots.split_evenly((1, 2)).iter().zip(Measure::BOTH) {
        panel(area, s, m)?;
    }
    legend(&key, s)?;
    root.present()
}

/// `error_vs_time.svg`: RMS error against time, log-log, a panel per [`Measure`]. Every
/// configuration is a faint line in its variant's colour (dashed with the acos table); the
/// configuration of each variant with the lowest final error is bold with markers; the Pareto
/// front is a black dotted line; the reference's own error estimate a grey dashed line.
pub fn svg(s: &BenchSummary) -> Result<String> {
    let mut out = String::new();
    draw(s, &mut out).map_err(|e| Error::Output {
        path: "error_vs_time.svg".into(),
        msg: format!("drawing the plot: {e}"),
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{pareto_front, Config, LitError, ReferenceInfo};
    use crate::reference::{ErrorParts, ErrorStats, OwnError, ReferenceSettings, ReferenceStats};

    /// Two configurations, three checkpoints each, no device needed.
    fn summary(scene: &str, with_points: bool) -> BenchSummary {
        let configs = vec![
            Config::new(Variant::HybridClamp, 64, 0.5, AcosMode::Exact),
            Config::new(Variant::Hemicube, 64, 0.5, AcosMode::Table),
        ];
        let mut checkpoints = Vec::new();
        for (c, scale) in [(0, 1.0), (1, 2.0)] {
            for (i, shots) in [1usize, 2, 4].into_iter().enumerate() {
                let e = scale * 0.5 / (1 + i) as f64;
                checkpoints.push(Checkpoint {
                    config: c,
                    shots,
                    time_s: 1e-3 * shots as f64,
                    unshot_fraction: 0.1,
                    error: ErrorStats {
                        rms_rel_error: 10.0 * e,
                        max_rel_error: 20.0 * e,
                        worst_object: ("floor".into(), 1.0),
                        floor: 1e-6,
                    },
                    lit: LitError {
                        rms_rel_error: e,
                        max_rel_error: 2.0 * e,
                        dark_area_fraction: 0.1,
                    },
                    finish_s: 1e-4,
                });
            }
        }
        if !with_points {
            checkpoints.clear();
        }
        BenchSummary {
            device: "test device".into(),
            scene: scene.into(),
            configs,
            pareto: pareto_front(&checkpoints, Measure::All),
            pareto_lit: pareto_front(&checkpoints, Measure::Lit),
            checkpoints,
            reference: ReferenceInfo {
                settings: ReferenceSettings::default(),
                error_estimate: 1e-3,
                // Both panels draw the estimate's line and its label.
                own_error: OwnError {
                    all: ErrorParts {
                        visibility: 1e-3,
                        quadrature: 0.0,
                        total: 1e-3,
                    },
                    lit: ErrorParts {
                        visibility: 1e-3,
                        quadrature: 0.0,
                        total: 1e-3,
                    },
                },
                stats: ReferenceStats::default(),
                time_s: 1.0,
            },
            sweep_s: 1.0,
            written: Vec::new(),
            markdown: String::new(),
        }
    }

    #[test]
    fn decade_labels_have_superscript_exponents() {
        assert_eq!(decade_label(1e-3), "10⁻³");
        assert_eq!(decade_label(1.0), "10⁰");
        assert_eq!(decade_label(1e12), "10¹²");
    }

    #[test]
    fn svg_has_both_panels_the_legend_and_escaped_text() {
        let svg = svg(&summary("a<b & c", true)).expect("svg");
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        for want in [
            "lit reference patches",
            "all reference patches",
            "RMS relative error",
            "solve time, s",
            "hybrid-clamp",
            "hemicube",
            "bold (lit): R 64, bias 0.5",
            "dotted: Pareto front",
            "reference&apos;s own error estimate",
            "a&lt;b &amp; c",
            "<polyline",
            "<circle",
        ] {
            assert!(svg.contains(want), "{want} missing");
        }
        assert!(!svg.contains("a<b"));
        // The defaults are marked only when they were swept: in both panels here.
        assert!(!svg.contains("\ndefaults\n"));
        let mut with_defaults = summary("d", true);
        with_defaults.configs[0] = Config::defaults();
        let marked = super::svg(&with_defaults).expect("svg");
        assert_eq!(marked.matches("\ndefaults\n").count(), 2, "{marked}");
    }

    #[test]
    fn svg_of_a_sweep_without_checkpoints() {
        let svg = svg(&summary("empty", false)).expect("svg");
        assert!(svg.contains("lit reference patches") && svg.trim_end().ends_with("</svg>"));
    }
}
