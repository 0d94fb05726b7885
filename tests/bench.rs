//! `miprad bench` on lavapipe with the validation layer: a tiny sweep on a small scene built in
//! code, checking the files it writes and that the errors it measures behave.

mod common;

use common::*;
use miprad::bench::{self, BenchSettings, Config, Measure};
use miprad::radiosity::decode::Variant;
use miprad::radiosity::formfactor::AcosMode;
use miprad::radiosity::solver::SolveSettings;
use miprad::reference::{self, ReferenceSettings};
use miprad::scene::Scene;

/// A closed unit box whose ceiling emits, with a floating two-sided square blocker (two quads
/// back to back) between ceiling and floor: shadows and partial occlusion, but no contact line
/// and no patch the reference leaves dark.
fn box_with_blocker() -> Scene {
    let mut s = closed_box([1.0, 1.0, 1.0], 0.6, 0.0);
    s.polygons[1].emission = [1.0; 3]; // the ceiling
    let (lo, hi, z) = (0.3, 0.7, 0.45);
    let up = quad(
        [[lo, lo, z], [hi, lo, z], [hi, hi, z], [lo, hi, z]],
        0.5,
        0.0,
        6,
    );
    let down = quad(
        [[lo, lo, z], [lo, hi, z], [hi, hi, z], [hi, lo, z]],
        0.5,
        0.0,
        6,
    );
    let mut polygons = s.polygons.clone();
    polygons.push(up);
    polygons.push(down);
    let mut objects = s.objects.clone();
    objects.push("blocker".into());
    Scene::from_polygons("box-with-blocker", polygons, objects)
}

/// Every tag opened is closed, in order: a check that the SVG is well-formed XML-ish (text is
/// escaped, so `<` only starts tags).
fn assert_balanced_tags(svg: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find('<') {
        let j = rest[i..].find('>').expect("unterminated tag") + i;
        let tag = &rest[i + 1..j];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "closing </{name}>"
            );
        } else if !tag.ends_with('/') && !tag.starts_with('?') && !tag.starts_with('!') {
            let name = tag.split_whitespace().next().expect("tag name");
            stack.push(name.to_string());
        }
        rest = &rest[j + 1..];
    }
    assert!(stack.is_empty(), "unclosed tags: {stack:?}");
}

#[test]
fn tiny_sweep_writes_csv_pareto_and_svg() {
    let scene = box_with_blocker();
    let out = temp_dir("sweep");
    let mut settings = BenchSettings::new(&scene, true, out.clone(), out.join("cache"));
    settings.reference = ReferenceSettings {
        level: 2,
        rays: 32,
        ..ReferenceSettings::default()
    };
    settings.configs = vec![
        Config::new(Variant::Analytic, 64, 0.5, AcosMode::Exact),
        Config::new(Variant::HybridClamp, 64, 0.5, AcosMode::Exact),
        Config::new(Variant::Hemicube, 64, 0.5, AcosMode::Exact),
        Config::new(Variant::HybridClamp, 64, 0.5, AcosMode::Table),
        Config::new(Variant::HybridClamp, 64, 0.5, AcosMode::Exact).with_paper_shooters(),
        Config::new(Variant::HybridClamp, 64, 0.5, AcosMode::Exact).with_refine_links(3),
    ];
    settings.checkpoints = bench::powers_of_two(64);
    let gpu = gpu();
    let mut calls = Vec::new();
    let summary = bench::run(&gpu, &scene, &settings, |d, t| calls.push((d, t))).expect("bench");
    assert_clean(&gpu);
    assert_eq!(calls, (0..=6).map(|d| (d, 6)).collect::<Vec<_>>());

    // The CSV: the settings and the measured columns first (variant .. max_rel_error), one row
    // per checkpoint, every field present.
    let csv = std::fs::read_to_string(out.join("results.csv")).expect("results.csv");
    let mut lines = csv.lines();
    let header = lines.next().expect("header");
    assert_eq!(header, bench::CSV_HEADER);
    assert!(header.starts_with(
        "variant,hemicube_res,lod_bias,acos,shots,time_s,rms_rel_error,max_rel_error,"
    ));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), summary.checkpoints.len());
    let columns = header.split(',').count();
    for r in &rows {
        assert_eq!(r.len(), columns, "{r:?}");
    }
    for (c, cfg) in summary.configs.iter().enumerate() {
        let n = summary.checkpoints.iter().filter(|k| k.config == c).count();
        // 1, 2, 4, ... 64 or fewer if the solve stopped at unshot 1 % first; at least 1..4.
        assert!((3..=7).contains(&n), "{}: {n} checkpoints", cfg.label());
        let ours: Vec<&Vec<&str>> = rows
            .iter()
            .filter(|r| {
                r[0] == cfg.variant.name()
                    && r[3] == bench::acos_name(cfg.acos)
                    && r[r.len() - 2] == if cfg.paper_shooters { "1" } else { "0" }
                    && r[r.len() - 1] == cfg.refine_links.to_string()
            })
            .collect();
        assert_eq!(ours.len(), n);
    }

    // Errors are finite and non-negative; time and shots grow.
    for k in &summary.checkpoints {
        for m in Measure::BOTH {
            let (rms, max) = k.errors(m);
            assert!(
                rms.is_finite() && rms >= 0.0 && max.is_finite() && max >= rms,
                "{k:?}"
            );
        }
        assert!(k.time_s > 0.0 && k.finish_s >= 0.0);
    }
    for w in summary.checkpoints.windows(2) {
        if w[0].config == w[1].config {
            assert!(w[1].shots > w[0].shots && w[1].time_s > w[0].time_s);
        }
    }
    // This scene has no dark patch, so both measures agree.
    assert_eq!(summary.checkpoints[0].lit.dark_area_fraction, 0.0);
    // The analytic variants improve from the first checkpoint to the last.
    for (c, cfg) in summary.configs.iter().enumerate() {
        if cfg.variant == Variant::Hemicube {
            continue;
        }
        let ks: Vec<_> = summary
            .checkpoints
            .iter()
            .filter(|k| k.config == c)
            .collect();
        let (first, last) = (ks[0], ks[ks.len() - 1]);
        assert!(
            last.error.rms_rel_error < 0.8 * first.error.rms_rel_error,
            "{}: {} -> {}",
            cfg.label(),
            first.error.rms_rel_error,
            last.error.rms_rel_error
        );
    }

    // Pareto: non-empty, ordered by time with falling error, containing the fastest point.
    assert!(!summary.pareto.is_empty());
    for w in summary.pareto.windows(2) {
        let (a, b) = (&summary.checkpoints[w[0]], &summary.checkpoints[w[1]]);
        assert!(a.time_s <= b.time_s && b.error.rms_rel_error < a.error.rms_rel_error);
    }
    let md = std::fs::read_to_string(out.join("pareto.md")).expect("pareto.md");
    assert!(
        md.contains("## Pareto front") && md.contains("| variant |"),
        "{md}"
    );
    assert!(md.contains("own error estimate"), "{md}");
    assert!(md.contains("acos table"), "{md}");
    assert_eq!(md, summary.markdown);

    let svg = std::fs::read_to_string(out.join("error_vs_time.svg")).expect("svg");
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(200)]);
    assert!(svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("<polyline"));
    assert_balanced_tags(&svg);

    assert_eq!(summary.written.len(), 3);
    // The reference was cached: a second lookup finds the file.
    assert!(reference::cache_path(&scene, &settings.reference, &out.join("cache")).exists());
    let _ = std::fs::remove_dir_all(&out);
}

// A checkpoint push-pulls every polygon; push-pull only moves pending dI, so it must change
// neither the later shots nor the final solution: the solve with checkpoints at 1, 2, 4, 8, 16
// ends where the one with a single checkpoint at 16 does.
#[test]
fn checkpoints_do_not_change_the_solution() {
    let scene = box_with_blocker();
    let dir = temp_dir("idempotent");
    let r = reference::solve_cached(
        &scene,
        &ReferenceSettings {
            level: 1,
            rays: 8,
            ..ReferenceSettings::default()
        },
        &dir,
    )
    .expect("reference");
    let mut s = SolveSettings::for_scene(&scene);
    s.max_res = 64;
    s.min_res = 16;
    let gpu = gpu();
    let many = bench::measure(&gpu, &scene, &s, &r, &[1, 2, 4, 8, 16], 0.0, true).expect("many");
    let one = bench::measure(&gpu, &scene, &s, &r, &[16], 0.0, false).expect("one");
    assert_clean(&gpu);
    assert_eq!(many.checkpoints.len(), 5);
    assert_eq!(one.checkpoints.len(), 1);
    let mut worst = 0.0f64;
    for p in 0..scene.polygons.len() {
        for ((na, a), (nb, b)) in many.hierarchy.leaves(p).zip(one.hierarchy.leaves(p)) {
            assert_eq!(na, nb);
            for k in 0..3 {
                worst = worst.max((a[k] - b[k]).abs() / b[k].abs().max(1e-300));
            }
        }
    }
    println!("largest relative difference {worst:e}");
    assert!(
        worst < 1e-12,
        "checkpoints changed the solution by {worst:e}"
    );
    let (a, b) = (&many.checkpoints[4], &one.checkpoints[0]);
    assert_eq!(a.shots, 16);
    assert!((a.error.rms_rel_error - b.error.rms_rel_error).abs() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}
