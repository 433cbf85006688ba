//! Bench command: how long replaying and re-processing a default-plan session take.
//!
//! `cargo bench --bench session` records a session of the default plan
//! (1 146 points) on the simulator, then times `gonio replay` (which must
//! reproduce it), `gonio replay --reprocess` and, after fitting every model in
//! both modes, `gonio report`, 7 runs each, and prints the median, minimum and
//! maximum wall time.

use std::process::{Command, Stdio};
use std::time::Instant;

fn run(args: &[&str]) -> f64 {
    let t = Instant::now();
    let st = Command::new(env!("CARGO_BIN_EXE_gonio"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    assert!(st.is_ok_and(|s| s.success()), "gonio {args:?} failed");
    t.elapsed().as_secs_f64()
}

fn report(what: &str, mut times: Vec<f64>) {
    times.sort_by(f64::total_cmp);
    println!(
        "{what:<28} median {:.3} s   min {:.3} s   max {:.3} s   ({} runs)",
        times[times.len() / 2],
        times[0],
        times[times.len() - 1],
        times.len()
    );
}

fn main() {
    let tmp = std::env::temp_dir().join(format!("gonio-bench-{}", std::process::id()));
    let session = tmp.join("s");
    let s = session.to_str().unwrap_or_default().to_string();
    let sweep = run(&["sweep", "--seed", "2", "--out", &s]);
    println!(
        "{:<28} {sweep:.3} s (1 146 points, 33 min of instrument time)",
        "sweep on the simulator"
    );
    let replay: Vec<f64> = (0..7)
        .map(|i| {
            let out = tmp.join(format!("r{i}"));
            run(&["replay", &s, "--out", out.to_str().unwrap_or_default()])
        })
        .collect();
    report("replay (reproduced)", replay);
    let reprocess: Vec<f64> = (0..7)
        .map(|i| {
            let out = tmp.join(format!("p{i}"));
            run(&["replay", &s, "--reprocess", "--out", out.to_str().unwrap_or_default()])
        })
        .collect();
    report("replay --reprocess", reprocess);
    run(&["fit", &s, "--mode", "both"]);
    let reports: Vec<f64> = (0..7)
        .map(|i| {
            let out = tmp.join(format!("report{i}"));
            run(&["report", &s, "--out", out.to_str().unwrap_or_default()])
        })
        .collect();
    report("report (fitted, both modes)", reports);
    let _ = std::fs::remove_dir_all(&tmp);
}
