//! A solve's timeline as Chrome trace-event JSON (`--trace FILE.json`), loadable in Perfetto or
//! `chrome://tracing`: one track for the CPU's stages of every shot (select with its delayed
//! push-pull, cull, render = record + submit + fence wait + map, decode, update) and one for the
//! GPU's spans from the timestamps (raster, then the copy to the staging buffer), placed inside
//! the CPU's render span they belong to. Times are microseconds from the solver's creation.
//!
//! Reading the paper's breakdown from it: form factors are the GPU track (raster + readback),
//! the hierarchy work the CPU's select, push-pull, decode and update. On lavapipe the "GPU" is
//! the CPU's own threads: `vkCmdWriteTimestamp` flushes the rasteriser and reads the CPU clock,
//! so raster is the rasterisation of the pass and readback the memcpy of the copy, and the
//! render span around them adds the driver's submission and fence overhead.

use crate::radiosity::solver::ShotTrace;
use serde_json::{json, Value};

const CPU: u32 = 1;
const GPU: u32 = 2;

fn span(name: &str, tid: u32, start_s: f64, dur_s: f64, shot: usize) -> Value {
    json!({
        "name": name,
        "cat": if tid == CPU { "cpu" } else { "gpu" },
        "ph": "X",
        "pid": 1,
        "tid": tid,
        "ts": start_s * 1e6,
        "dur": dur_s.max(0.0) * 1e6,
        "args": { "shot": shot },
    })
}

/// The trace-event document of `shots` (one [`ShotTrace`] per shot, in order).
pub fn chrome_trace(shots: &[ShotTrace], device: &str) -> Value {
    let mut events = vec![
        json!({"name": "process_name", "ph": "M", "pid": 1, "args": {"name": format!("miprad on {device}")}}),
        json!({"name": "thread_name", "ph": "M", "pid": 1, "tid": CPU, "args": {"name": "CPU stages"}}),
        json!({"name": "thread_name", "ph": "M", "pid": 1, "tid": GPU, "args": {"name": "GPU timestamps"}}),
    ];
    for (i, s) in shots.iter().enumerate() {
        let mut t = s.start_s;
        events.push(span("select", CPU, t, s.select_s, i));
        // The push-pull runs inside the choice; shown at its start.
        events.push(span("push-pull", CPU, t, s.push_pull_s.min(s.select_s), i));
        t += s.select_s;
        events.push(span("cull", CPU, t, s.cull_s, i));
        t += s.cull_s;
        events.push(span("render (record, submit, wait)", CPU, t, s.render_s, i));
        events.push(span("raster", GPU, t, s.raster_s, i));
        events.push(span("readback", GPU, t + s.raster_s, s.readback_s, i));
        t += s.render_s;
        events.push(span("decode", CPU, t, s.decode_s, i));
        t += s.decode_s;
        events.push(span("update", CPU, t, s.update_s, i));
    }
    json!({ "traceEvents": events, "displayTimeUnit": "ms" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shot_has_one_span_of_each_stage_in_order_on_its_track() {
        let shots: Vec<ShotTrace> = (0..3)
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
        let doc = chrome_trace(&shots, "test");
        // Valid JSON that reads back the same.
        let text = serde_json::to_string(&doc).unwrap();
        let back: Value = serde_json::from_str(&text).unwrap();
        let events = back["traceEvents"].as_array().unwrap();
        let spans: Vec<&Value> = events.iter().filter(|e| e["ph"] == "X").collect();
        assert_eq!(spans.len(), 3 * 8);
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
            assert_eq!(
                spans.iter().filter(|e| e["name"] == name).count(),
                3,
                "{name}"
            );
        }
        // The CPU stages of a shot follow each other; the GPU spans lie inside the render span.
        for shot in 0..3 {
            let of = |n: &str| {
                spans
                    .iter()
                    .find(|e| e["name"] == n && e["args"]["shot"] == shot)
                    .unwrap()
            };
            let end = |e: &Value| e["ts"].as_f64().unwrap() + e["dur"].as_f64().unwrap();
            let ts = |e: &Value| e["ts"].as_f64().unwrap();
            let order = [
                "select",
                "cull",
                "render (record, submit, wait)",
                "decode",
                "update",
            ];
            for w in order.windows(2) {
                assert!((end(of(w[0])) - ts(of(w[1]))).abs() < 1e-6, "{w:?}");
            }
            let render = of("render (record, submit, wait)");
            assert!(ts(of("raster")) >= ts(render) && end(of("readback")) <= end(render) + 1e-6);
            assert_eq!(of("raster")["tid"], GPU);
        }
    }
}
