//! The command line as a user meets it: exit codes and one clear error line.

mod common;

use common::*;

#[test]
fn help_documents_the_commands() {
    let (code, out, _) = miprad(["--help"]);
    assert_eq!(code, 0);
    for c in ["solve", "render", "bench", "info", "devices"] {
        assert!(out.contains(c), "--help lacks {c}: {out}");
    }
    let (code, out, _) = miprad(["solve", "--help"]);
    assert_eq!(code, 0);
    for o in [
        "--shots",
        "--until",
        "--ff",
        "--hemicube",
        "--lod-bias",
        "--near-receiver",
        "--max-level",
        "--acos",
        "--max-aspect",
        "--relax",
        "--overshoot",
        "--accel",
        "--tolerance",
        "--no-closure",
        "--report",
        "--validate",
    ] {
        assert!(out.contains(o), "solve --help lacks {o}");
    }
}

#[test]
fn failures_are_one_error_line_and_exit_one() {
    let cases: [(&[&str], &str); 8] = [
        (
            &["solve", "/nonexistent/scene.obj"],
            "/nonexistent/scene.obj",
        ),
        (
            &["solve", &cornell(), "--max-aspect", "0.5"],
            "--max-aspect",
        ),
        (
            &["bench", &cornell(), "--max-aspect", "nan"],
            "--max-aspect",
        ),
        (&["solve", &cornell(), "--relax", "--overshoot"], "--accel"),
        (&["solve", &cornell(), "--hemicube", "7"], "--hemicube"),
        (&["solve", &cornell(), "--max-level", "13"], "--max-level"),
        (
            &["solve", &cornell(), "--near-receiver", "nan"],
            "--near-receiver",
        ),
        (
            &["solve", &cornell(), "--device", "no-such-gpu"],
            "no-such-gpu",
        ),
    ];
    for (args, needle) in cases {
        let (code, _, err) = miprad(args);
        assert_eq!(code, 1, "{args:?}: {err}");
        let lines: Vec<&str> = err.lines().filter(|l| !l.starts_with("warning:")).collect();
        assert_eq!(lines.len(), 1, "{args:?}: {err}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(needle),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn solve_writes_a_complete_report_or_none() {
    let dir = temp_dir("report");
    let report = dir.join("r.json");
    let r = report.to_str().unwrap();
    let (code, out, err) = miprad([
        "solve",
        &cornell(),
        "--shots",
        "3",
        // The level histogram counts each link where the mip selection put it, and a refined
        // link becomes several: without refinement the two counts must agree.
        "--refine-strong",
        "0",
        "--validate",
        "--report",
        r,
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("raster (GPU)"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["shots"], 3);
    for key in [
        "total",
        "raster",
        "readback",
        "decode",
        "update",
        "push_pull",
        "select",
    ] {
        assert!(json["timing_s"][key].as_f64().is_some(), "timing_s.{key}");
    }
    assert_eq!(json["objects"].as_array().unwrap().len(), 8);
    assert!(json["scene"]["leaves"].as_u64().unwrap() > 0);
    // Every link of every shot counted once by its level.
    let by_level: u64 = json["links_by_level"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .sum();
    let links: u64 = json["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["links"].as_u64().unwrap())
        .sum();
    assert!(links > 0);
    assert_eq!(by_level, links);
    // An unwritable report path fails before any work and leaves nothing behind.
    let bad = dir.join("missing-dir").join("r.json");
    let (code, _, err) = miprad([
        "solve",
        &cornell(),
        "--shots",
        "1",
        "--report",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

// A floor wound the wrong way (its front faces down, away from the lamp above it) receives
// nothing: the solve succeeds but says why the result is dark. Expected: one warning naming
// the cause; none for the Cornell box.
#[test]
fn a_scene_no_light_reaches_is_warned_about() {
    let d = temp_dir("dark");
    std::fs::write(
        d.join("s.mtl"),
        "newmtl lamp\nKd 0 0 0\nKe 1 1 1\nnewmtl grey\nKd 0.5 0.5 0.5\n",
    )
    .unwrap();
    // Lamp at z = 1 facing down (clockwise seen from above); floor at z = 0 also facing down.
    std::fs::write(
        d.join("s.obj"),
        "mtllib s.mtl\nv 0 0 1\nv 0 1 1\nv 1 1 1\nv 1 0 1\nv -1 -1 0\nv -1 2 0\nv 2 2 0\nv 2 -1 0\n\
         o lamp\nusemtl lamp\nf 1 2 3 4\no floor\nusemtl grey\nf 5 6 7 8\n",
    )
    .unwrap();
    let obj = d.join("s.obj");
    let (code, _, err) = miprad(["solve", obj.to_str().unwrap(), "--shots", "2"]);
    assert_eq!(code, 0, "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(
        warnings[0].contains("no light reached any reflecting surface")
            && warnings[0].contains("winding"),
        "{err}"
    );
    let (code, _, err) = miprad(["solve", &cornell(), "--shots", "2"]);
    assert_eq!(code, 0);
    assert!(!err.contains("no light reached"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn trace_writes_one_span_set_per_shot() {
    let dir = temp_dir("trace");
    let trace = dir.join("t.json");
    let (code, _, err) = miprad([
        "solve",
        &cornell(),
        "--shots",
        "3",
        "--hemicube",
        "64",
        "--validate",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&trace).unwrap()).expect("valid JSON");
    let spans: Vec<&serde_json::Value> = doc["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["ph"] == "X")
        .collect();
    for name in [
        "select",
        "push-pull",
        "cull",
        "render (record, submit, wait)",
        "raster",
        "readback",
        "decode",
        "update",
    ] {
        let shots: Vec<u64> = spans
            .iter()
            .filter(|e| e["name"] == name)
            .map(|e| e["args"]["shot"].as_u64().unwrap())
            .collect();
        assert_eq!(shots, vec![0, 1, 2], "{name}");
    }
    // A trace needs a solve: refused with a saved solution.
    let (code, _, err) = miprad([
        "render",
        &cornell(),
        "-o",
        dir.join("x.png").to_str().unwrap(),
        "--solution",
        dir.join("none.mrad").to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
}

/// The spans of shots `range` in a trace file, counted from its JSON.
fn spans_in(trace: &std::path::Path, range: std::ops::Range<u64>) -> usize {
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(trace).unwrap()).unwrap();
    doc["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["ph"] == "X" && range.contains(&e["args"]["shot"].as_u64().unwrap()))
        .count()
}

#[test]
fn timeline_draws_a_real_trace_and_refuses_bad_input() {
    let dir = temp_dir("timeline");
    let trace = dir.join("t.json");
    let t = trace.to_str().unwrap();
    let (code, _, err) = miprad([
        "solve",
        &cornell(),
        "--shots",
        "14",
        "--hemicube",
        "64",
        "--validate",
        "--trace",
        t,
    ]);
    assert_eq!(code, 0, "{err}");
    let svg = dir.join("t.svg");
    let s = svg.to_str().unwrap();
    let rects = |path: &std::path::Path| {
        std::fs::read_to_string(path)
            .unwrap()
            .matches("class=\"span\"")
            .count()
    };
    // Default window: the first ten shots.
    let (code, out, err) = miprad(["timeline", t, "-o", s]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("shots 0..10 (of 14)"), "{out}");
    assert_eq!(rects(&svg), spans_in(&trace, 0..10));
    // A chosen window, and one clipped to the trace.
    let (code, _, err) = miprad(["timeline", t, "-o", s, "--shots", "3..5"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(rects(&svg), spans_in(&trace, 3..5));
    assert!(spans_in(&trace, 3..5) >= 2 * 8);
    let (code, out, err) = miprad(["timeline", t, "-o", s, "--shots", "12..40"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("shots 12..14 (of 14)"), "{out}");
    assert_eq!(rects(&svg), spans_in(&trace, 12..14));

    // Refusals: one error line, exit 1, nothing written.
    let not_json = dir.join("not.json");
    std::fs::write(&not_json, "{\"traceEvents\": [").unwrap();
    let no_shot = dir.join("no_shot.json");
    std::fs::write(
        &no_shot,
        r#"{"traceEvents": [{"ph": "X", "name": "raster", "tid": 2, "ts": 0, "dur": 1}]}"#,
    )
    .unwrap();
    let fresh = dir.join("fresh.svg");
    let f = fresh.to_str().unwrap();
    let (png, none) = (dir.join("t.png"), dir.join("none.json"));
    let cases: [(Vec<&str>, &str); 7] = [
        (
            vec!["timeline", not_json.to_str().unwrap(), "-o", f],
            "not JSON",
        ),
        (
            vec!["timeline", no_shot.to_str().unwrap(), "-o", f],
            "args.shot",
        ),
        (vec!["timeline", t, "-o", f, "--shots", "20..30"], "0..14"),
        (vec!["timeline", t, "-o", f, "--shots", "5..5"], "--shots"),
        (vec!["timeline", t, "-o", f, "--shots", "5"], "A..B"),
        (vec!["timeline", t, "-o", png.to_str().unwrap()], ".svg"),
        (
            vec!["timeline", none.to_str().unwrap(), "-o", f],
            "none.json",
        ),
    ];
    for (args, needle) in cases {
        let (code, out, err) = miprad(&args);
        assert_eq!(code, 1, "{args:?}: {out} {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: {err}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(needle),
            "{args:?}: {err}"
        );
        assert!(!fresh.exists(), "{args:?} wrote output");
    }
    assert!(
        !files_in(&dir).iter().any(|n| n.contains(".tmp")),
        "{:?}",
        files_in(&dir)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
