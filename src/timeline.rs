//! A picture of a solve's timeline (`miprad timeline TRACE.json -o OUT.svg`): the spans a
//! `--trace` file holds ([`crate::trace`]) for a window of shots, one row per track (the CPU's
//! stages, the GPU's timestamps), each stage in its own colour, a legend with each stage's time
//! in the window, and the shots' starts marked. A whole solve has thousands of shots, far too
//! many to see, hence the window (`--shots A..B`).
//!
//! SVG is written directly rather than with `plotters`: the picture is rectangles and text, and
//! every span becomes exactly one `<rect class="span">` (with a `<title>` naming it), which
//! keeps the output checkable. A span that lies inside an earlier one of its track (the
//! push-pull inside the shooter choice) is drawn as a lower bar within it.

use crate::error::{Error, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// One complete span (`"ph": "X"`) of a trace: microseconds, as the trace has them.
#[derive(Clone, Debug, PartialEq)]
pub struct Span {
    pub name: String,
    /// The trace's `tid`.
    pub track: u64,
    pub start_us: f64,
    pub dur_us: f64,
    /// `args.shot`: the shot's index in the trace.
    pub shot: usize,
}

/// What a timeline is drawn from: the spans of a trace and the names of its tracks.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// The process name (`miprad on DEVICE`), if the trace names one.
    pub process: Option<String>,
    /// `(tid, name)` of each track the trace names (`thread_name` metadata).
    pub track_names: Vec<(u64, String)>,
    pub spans: Vec<Span>,
}

/// The default window: the first ten shots.
pub const DEFAULT_SHOTS: (usize, usize) = (0, 10);

/// Parses `A..B` (shots A to B - 1, `A < B`) as the command line gives it.
pub fn parse_shot_range(s: &str) -> std::result::Result<(usize, usize), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected A..B (shots A to B - 1), got {s:?}"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|e| format!("{t:?} in {s:?}: {e}"))
    };
    let (a, b) = (num(a)?, num(b)?);
    if a >= b {
        return Err(format!("{s:?} is empty: A..B needs A < B"));
    }
    Ok((a, b))
}

fn field<'a>(e: &'a Value, key: &str, i: usize) -> std::result::Result<&'a Value, String> {
    e.get(key)
        .ok_or_else(|| format!("event {i} has no {key:?}"))
}

impl Trace {
    /// Parses trace-event JSON: the object form (`{"traceEvents": [...]}`, as `--trace` writes
    /// it) or a bare array of events. Every span must carry a name, a numeric `tid`, finite
    /// `ts`, a finite non-negative `dur` and an integer `args.shot`; metadata names the tracks;
    /// other phases are ignored. `Err` is the reason, for [`Trace::read`] to place.
    pub fn parse(text: &str) -> std::result::Result<Trace, String> {
        let doc: Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let events = match &doc {
            Value::Array(a) => a,
            Value::Object(o) => o
                .get("traceEvents")
                .and_then(Value::as_array)
                .ok_or("no \"traceEvents\" array")?,
            _ => return Err("neither a trace object nor an array of events".into()),
        };
        let mut trace = Trace::default();
        for (i, e) in events.iter().enumerate() {
            let ph = field(e, "ph", i)?
                .as_str()
                .ok_or_else(|| format!("event {i}: \"ph\" is not a string"))?;
            match ph {
                "X" => {
                    let name = field(e, "name", i)?
                        .as_str()
                        .ok_or_else(|| format!("event {i}: \"name\" is not a string"))?;
                    let what = |key: &str, why: &str| format!("event {i} ({name}): {key} {why}");
                    let track = field(e, "tid", i)?
                        .as_u64()
                        .ok_or_else(|| what("tid", "is not a non-negative integer"))?;
                    let start_us = field(e, "ts", i)?
                        .as_f64()
                        .filter(|t| t.is_finite())
                        .ok_or_else(|| what("ts", "is not a finite number"))?;
                    let dur_us = field(e, "dur", i)?
                        .as_f64()
                        .filter(|d| d.is_finite() && *d >= 0.0)
                        .ok_or_else(|| what("dur", "is not a finite non-negative number"))?;
                    let shot = e
                        .get("args")
                        .and_then(|a| a.get("shot"))
                        .and_then(Value::as_u64)
                        .ok_or_else(|| what("args.shot", "is missing or not an integer"))?;
                    trace.spans.push(Span {
                        name: name.to_string(),
                        track,
                        start_us,
                        dur_us,
                        shot: shot as usize,
                    });
                }
                "M" => {
                    let label = e
                        .get("args")
                        .and_then(|a| a.get("name"))
                        .and_then(Value::as_str)
                        .map(str::to_string);
                    match (e.get("name").and_then(Value::as_str), label) {
                        (Some("process_name"), Some(l)) => trace.process = Some(l),
                        (Some("thread_name"), Some(l)) => {
                            let tid = field(e, "tid", i)?.as_u64().ok_or_else(|| {
                                format!("event {i} (thread_name): tid is not an integer")
                            })?;
                            trace.track_names.push((tid, l));
                        }
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        if trace.spans.is_empty() {
            return Err("no spans (events with \"ph\": \"X\")".into());
        }
        Ok(trace)
    }

    /// Reads and parses the trace at `path`.
    pub fn read(path: &Path) -> Result<Trace> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        Trace::parse(&text).map_err(|msg| Error::Trace {
            path: path.to_path_buf(),
            msg,
        })
    }

    /// One more than the largest shot index.
    pub fn shots(&self) -> usize {
        self.spans.iter().map(|s| s.shot + 1).max().unwrap_or(0)
    }

    /// The spans of shots `first..end`.
    pub fn window(&self, first: usize, end: usize) -> impl Iterator<Item = &Span> {
        self.spans
            .iter()
            .filter(move |s| (first..end).contains(&s.shot))
    }
}

/// The colour of each stage [`crate::trace`] writes.
fn known_colour(name: &str) -> Option<&'static str> {
    Some(match name {
        "select" => "#1f77b4",
        "push-pull" => "#aec7e8",
        "cull" => "#9467bd",
        "render (record, submit, wait)" => "#c7c7c7",
        "raster" => "#d62728",
        "readback" => "#ff7f0e",
        "decode" => "#2ca02c",
        "update" => "#98df8a",
        _ => return None,
    })
}

/// Colours for stages of other names, in order of appearance (then repeated).
const PALETTE: [&str; 6] = [
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#393b79",
];

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A step of 1, 2 or 5 times a power of ten near `span / 8`.
fn tick_step(span: f64) -> f64 {
    let raw = (span / 8.0).max(1e-9);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * p)
}

const WIDTH: f64 = 1200.0;
const LEFT: f64 = 150.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 64.0;
const ROW: f64 = 46.0;
const GAP: f64 = 14.0;
const LEGEND_COLUMN: f64 = 255.0;
const FONT: &str = "font-family=\"sans-serif\"";

/// The SVG of shots `first..end` of `trace` (clipped to its shots). `Err` when the window
/// holds no shot of the trace.
pub fn svg(trace: &Trace, first: usize, end: usize) -> std::result::Result<String, String> {
    let shots = trace.shots();
    let spans: Vec<&Span> = trace.window(first, end).collect();
    if spans.is_empty() {
        return Err(format!(
            "no spans in shots {first}..{end}: the trace has shots 0..{shots}"
        ));
    }
    let end = end.min(shots);
    let t0 = spans
        .iter()
        .map(|s| s.start_us)
        .fold(f64::INFINITY, f64::min);
    let t1 = spans
        .iter()
        .map(|s| s.start_us + s.dur_us)
        .fold(f64::NEG_INFINITY, f64::max);
    let length = (t1 - t0).max(1e-3);
    let plot = WIDTH - LEFT - RIGHT;
    let x = |t: f64| LEFT + (t - t0) / length * plot;

    // Tracks in tid order; stages in order of first appearance.
    let mut tracks: Vec<u64> = spans.iter().map(|s| s.track).collect();
    tracks.sort_unstable();
    tracks.dedup();
    let mut stages: Vec<(&str, u64, f64)> = Vec::new();
    for s in &spans {
        match stages
            .iter_mut()
            .find(|(n, t, _)| *n == s.name && *t == s.track)
        {
            Some(e) => e.2 += s.dur_us,
            None => stages.push((&s.name, s.track, s.dur_us)),
        }
    }
    let mut colours: Vec<(&str, &'static str)> = Vec::new();
    let mut unknown = 0;
    for (name, _, _) in &stages {
        if !colours.iter().any(|(n, _)| n == name) {
            let c = known_colour(name).unwrap_or_else(|| {
                unknown += 1;
                PALETTE[(unknown - 1) % PALETTE.len()]
            });
            colours.push((name, c));
        }
    }
    let colour_of = |name: &str| {
        colours
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, c)| *c)
            .unwrap_or("#000000")
    };
    let row_y = |track: u64| {
        let i = tracks.iter().position(|&t| t == track).unwrap_or(0) as f64;
        TOP + i * (ROW + GAP)
    };
    let axis_y = TOP + tracks.len() as f64 * (ROW + GAP) - GAP + 6.0;
    let per_row = ((WIDTH - 40.0) / LEGEND_COLUMN).floor().max(1.0) as usize;
    let legend_y = axis_y + 46.0;
    let height = legend_y + (stages.len().div_ceil(per_row)) as f64 * 22.0 + 10.0;

    let mut out = String::new();
    let w = &mut out;
    // `write!` into a String cannot fail.
    let _ = writeln!(
        w,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{height:.0}\" viewBox=\"0 0 {WIDTH} {height:.0}\">"
    );
    let _ = writeln!(
        w,
        "<rect class=\"background\" x=\"0\" y=\"0\" width=\"{WIDTH}\" height=\"{height:.0}\" fill=\"#ffffff\"/>"
    );
    let title = format!(
        "{}: shots {first}-{} of {shots}, {:.2} ms ({:.2} ms per shot)",
        trace.process.as_deref().unwrap_or("trace"),
        end - 1,
        length / 1e3,
        length / 1e3 / (end - first) as f64
    );
    let _ = writeln!(
        w,
        "<text x=\"{LEFT}\" y=\"22\" {FONT} font-size=\"15\" font-weight=\"bold\">{}</text>",
        escape(&title)
    );

    // Shot starts: a dashed line over every track, numbered where there is room.
    let mut starts: Vec<(usize, f64)> = Vec::new();
    for s in &spans {
        match starts.iter_mut().find(|(k, _)| *k == s.shot) {
            Some(e) => e.1 = e.1.min(s.start_us),
            None => starts.push((s.shot, s.start_us)),
        }
    }
    starts.sort_by_key(|&(k, _)| k);
    // A label where it does not run into the one before (about 6.5 px per character at 11).
    let mut free_from = f64::NEG_INFINITY;
    for &(k, t) in &starts {
        let _ = writeln!(
            w,
            "<line class=\"shot\" x1=\"{0:.2}\" y1=\"{1:.1}\" x2=\"{0:.2}\" y2=\"{2:.1}\" stroke=\"#999999\" stroke-dasharray=\"3,3\"/>",
            x(t),
            TOP - 14.0,
            axis_y
        );
        let label = format!("shot {k}");
        if x(t) >= free_from {
            free_from = x(t) + 2.0 + 6.5 * label.len() as f64 + 4.0;
            let _ = writeln!(
                w,
                "<text x=\"{:.2}\" y=\"{:.1}\" {FONT} font-size=\"11\" fill=\"#555555\">{label}</text>",
                x(t) + 2.0,
                TOP - 4.0
            );
        }
    }

    // Track labels and the spans, nested ones lower and thinner.
    for &track in &tracks {
        let y = row_y(track);
        let label = trace
            .track_names
            .iter()
            .find(|(t, _)| *t == track)
            .map(|(_, n)| n.clone())
            .unwrap_or_else(|| format!("track {track}"));
        let _ = writeln!(
            w,
            "<text x=\"{:.1}\" y=\"{:.1}\" {FONT} font-size=\"13\" text-anchor=\"end\">{}</text>",
            LEFT - 8.0,
            y + ROW / 2.0 + 4.0,
            escape(&label)
        );
        let mut mine: Vec<&Span> = spans.iter().copied().filter(|s| s.track == track).collect();
        mine.sort_by(|a, b| {
            a.start_us
                .total_cmp(&b.start_us)
                .then(b.dur_us.total_cmp(&a.dur_us))
        });
        let mut open: Vec<f64> = Vec::new(); // ends of the spans enclosing this one
        for s in mine {
            let end_us = s.start_us + s.dur_us;
            while open
                .last()
                .is_some_and(|&e| e < end_us - 1e-6 || e <= s.start_us)
            {
                open.pop();
            }
            let depth = open.len().min(3) as f64;
            open.push(end_us);
            let h = ROW * (1.0 - 0.3 * depth);
            let _ = writeln!(
                w,
                "<rect class=\"span\" x=\"{:.2}\" y=\"{:.2}\" width=\"{:.2}\" height=\"{h:.2}\" fill=\"{}\" stroke=\"#ffffff\" stroke-width=\"0.3\"><title>{}, shot {}: {:.3} ms</title></rect>",
                x(s.start_us),
                y + ROW - h,
                (s.dur_us / length * plot).max(0.5),
                colour_of(&s.name),
                escape(&s.name),
                s.shot,
                s.dur_us / 1e3
            );
        }
    }

    // The time axis, ms since the solve began (the trace's clock).
    let _ = writeln!(
        w,
        "<line x1=\"{LEFT}\" y1=\"{axis_y:.1}\" x2=\"{:.1}\" y2=\"{axis_y:.1}\" stroke=\"#333333\"/>",
        WIDTH - RIGHT
    );
    let step = tick_step(length / 1e3);
    let mut tick = (t0 / 1e3 / step).ceil() * step;
    while tick * 1e3 <= t1 + 1e-9 {
        let tx = x(tick * 1e3);
        let digits = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        let _ = writeln!(
            w,
            "<line x1=\"{tx:.2}\" y1=\"{axis_y:.1}\" x2=\"{tx:.2}\" y2=\"{:.1}\" stroke=\"#333333\"/><text x=\"{tx:.2}\" y=\"{:.1}\" {FONT} font-size=\"11\" text-anchor=\"middle\">{tick:.digits$}</text>",
            axis_y + 4.0,
            axis_y + 16.0
        );
        tick += step;
    }
    let _ = writeln!(
        w,
        "<text x=\"{:.1}\" y=\"{:.1}\" {FONT} font-size=\"12\" text-anchor=\"middle\">ms since the solve began</text>",
        LEFT + plot / 2.0,
        axis_y + 32.0
    );

    // Legend: each stage's colour and its time in the window.
    for (i, (name, track, total)) in stages.iter().enumerate() {
        let lx = 20.0 + (i % per_row) as f64 * LEGEND_COLUMN;
        let ly = legend_y + (i / per_row) as f64 * 22.0;
        let on = if tracks.len() > 1 {
            trace
                .track_names
                .iter()
                .find(|(t, _)| t == track)
                .map(|(_, n)| format!(" ({})", n.split_whitespace().next().unwrap_or("")))
                .unwrap_or_default()
        } else {
            String::new()
        };
        let _ = writeln!(
            w,
            "<rect class=\"swatch\" x=\"{lx:.1}\" y=\"{:.1}\" width=\"14\" height=\"14\" fill=\"{}\"/><text x=\"{:.1}\" y=\"{ly:.1}\" {FONT} font-size=\"12\">{}{} {:.2} ms</text>",
            ly - 11.0,
            colour_of(name),
            lx + 19.0,
            escape(name),
            escape(&on),
            total / 1e3
        );
    }
    let _ = writeln!(w, "</svg>");
    Ok(out)
}

/// Checks, before any work, that `out` names an `.svg` file that can be written.
pub fn check_output(out: &Path) -> Result<()> {
    let svg = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    if !svg {
        return Err(Error::Output {
            path: out.to_path_buf(),
            msg: "a timeline is written as SVG: name it .svg".into(),
        });
    }
    crate::output::check_writable(out)
}

/// Reads the trace at `trace_path` and writes the SVG of shots `first..end` to `out`
/// atomically; returns the window drawn (clipped to the trace) and the trace's shot count.
pub fn write(
    trace_path: &Path,
    out: &Path,
    first: usize,
    end: usize,
) -> Result<(usize, usize, usize)> {
    let trace = Trace::read(trace_path)?;
    let picture = svg(&trace, first, end).map_err(|msg| Error::Trace {
        path: trace_path.to_path_buf(),
        msg,
    })?;
    crate::output::write_atomic(out, picture.as_bytes())?;
    let shots = trace.shots();
    Ok((first, end.min(shots), shots))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radiosity::solver::ShotTrace;

    fn trace_text(n: usize) -> String {
        let shots: Vec<ShotTrace> = (0..n)
            .map(|i| ShotTrace {
                start_s: 0.01 * i as f64,
                select_s: 1e-3,
                push_pull_s: 2e-4,
                cull_s: 1e-4,
                render_s: 5e-3,
                raster_s: 3e-3,
                readback_s: 1e-3,
                decode_s: 2e-3,
                update_s: 5e-4,
            })
            .collect();
        serde_json::to_string(&crate::trace::chrome_trace(&shots, "test device")).unwrap()
    }

    #[test]
    fn reads_what_trace_writes() {
        let t = Trace::parse(&trace_text(4)).unwrap();
        assert_eq!(t.shots(), 4);
        assert_eq!(t.spans.len(), 4 * 8);
        assert_eq!(t.process.as_deref(), Some("miprad on test device"));
        assert_eq!(t.track_names.len(), 2);
        let raster = t.spans.iter().find(|s| s.name == "raster" && s.shot == 2);
        let raster = raster.unwrap();
        assert!((raster.start_us - (0.02 + 1e-3 + 1e-4) * 1e6).abs() < 1e-6);
        assert!((raster.dur_us - 3e3).abs() < 1e-6);
    }

    #[test]
    fn one_rect_per_span_of_the_window() {
        let t = Trace::parse(&trace_text(20)).unwrap();
        let picture = svg(&t, 3, 7).unwrap();
        assert_eq!(picture.matches("class=\"span\"").count(), 4 * 8);
        assert_eq!(picture.matches("class=\"swatch\"").count(), 8);
        assert!(picture.contains("shots 3-6 of 20"), "{picture}");
        // Clipped to the trace; a window past it is refused.
        let all = svg(&t, 15, 100).unwrap();
        assert_eq!(all.matches("class=\"span\"").count(), 5 * 8);
        let e = svg(&t, 20, 30).unwrap_err();
        assert!(e.contains("shots 20..30") && e.contains("0..20"), "{e}");
    }

    #[test]
    fn invalid_traces_are_refused_with_a_reason() {
        for (text, needle) in [
            ("", "not JSON"),
            ("{\"a\": 1}", "traceEvents"),
            ("3", "neither"),
            ("{\"traceEvents\": []}", "no spans"),
            ("[{\"ph\": \"X\", \"name\": \"a\", \"tid\": 1, \"ts\": 0}]", "\"dur\""),
            (
                "[{\"ph\": \"X\", \"name\": \"a\", \"tid\": 1, \"ts\": 0, \"dur\": -1, \"args\": {\"shot\": 0}}]",
                "dur is not",
            ),
            (
                "[{\"ph\": \"X\", \"name\": \"a\", \"tid\": 1, \"ts\": 0, \"dur\": 1}]",
                "args.shot",
            ),
            ("[{\"name\": \"a\"}]", "\"ph\""),
        ] {
            let e = Trace::parse(text).unwrap_err();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }

    #[test]
    fn shot_ranges() {
        assert_eq!(parse_shot_range("0..10"), Ok((0, 10)));
        assert_eq!(parse_shot_range("5..6"), Ok((5, 6)));
        for bad in ["5", "6..5", "3..3", "a..4", "-1..3", "..4"] {
            assert!(parse_shot_range(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn names_are_escaped_and_unknown_stages_get_colours() {
        let text = r#"[{"ph":"X","name":"a<b","tid":7,"ts":0,"dur":5,"args":{"shot":0}},
                      {"ph":"X","name":"c&d","tid":7,"ts":5,"dur":5,"args":{"shot":1}}]"#;
        let t = Trace::parse(text).unwrap();
        let picture = svg(&t, 0, 10).unwrap();
        assert!(picture.contains("a&lt;b") && picture.contains("c&amp;d"));
        assert!(!picture.contains("a<b"));
        assert!(picture.contains("track 7"));
        assert!(picture.contains(PALETTE[0]) && picture.contains(PALETTE[1]));
    }
}
