//! Sessions that hold: one process at a time, nothing left by a sweep whose
//! instrument never answered, resumes over the same kind of link with the
//! same simulator, and a torn transcript repaired before the next run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn plan() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/small-plan.toml")
}

/// `gonio sweep` of the small plan, with `args`.
fn sweep(args: &[&str]) -> Output {
    gonio()
        .arg("sweep")
        .args(args)
        .arg("--config")
        .arg(plan())
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Cuts the last `n` data rows off `measurements.csv`, as a hand edit would.
fn delete_rows(dir: &Path, n: usize) {
    let path = dir.join("measurements.csv");
    let body = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<&str> = body.lines().collect();
    lines.truncate(lines.len() - n);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
}

fn data_rows(dir: &Path) -> usize {
    let body = std::fs::read_to_string(dir.join("measurements.csv")).unwrap();
    body.lines().filter(|l| !l.starts_with('#')).count() - 1
}

#[test]
fn a_second_process_on_a_session_in_use_is_refused_at_once_and_the_session_stays_replayable() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("sim.toml");
    // A real-time simulator whose lamp takes 30 s to warm: the first sweep holds the session meanwhile.
    std::fs::write(
        &cfg,
        "[motion]\narm_speed_dps = 1000.0\narm_accel_dps2 = 10000.0\nrot_speed_dps = 1000.0\nrot_accel_dps2 = 10000.0\n[lamp]\nwarmup_s = 30.0\n",
    )
    .unwrap();
    let (mut sim, addr) = crate::common::sim_on_tcp(&["--realtime".as_ref(), "--config".as_ref(), cfg.as_os_str()]);
    let s = tmp.path().join("s");
    let mut first = gonio()
        .args(["sweep", "--tcp", &addr, "--config"])
        .arg(plan())
        .arg("--out")
        .arg(&s)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    while !s.join("manifest.toml").exists() {
        assert!(first.try_wait().unwrap().is_none(), "the first sweep ended early");
        std::thread::sleep(Duration::from_millis(2));
    }
    let pid = first.id().to_string();
    let resume = gonio()
        .args(["sweep", "--tcp", &addr, "--resume"])
        .arg(&s)
        .output()
        .unwrap();
    let again = sweep(&["--tcp", &addr, "--out", s.to_str().unwrap()]);
    // Then the first is stopped (Ctrl-C) and ends as it would have alone.
    let st = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(st.success());
    let done = first.wait().unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    for o in [&resume, &again] {
        assert_eq!(o.status.code(), Some(2), "{}", text(o));
        assert!(
            text(o).contains("in use by gonio process") && text(o).contains(&pid),
            "{}",
            text(o)
        );
    }
    assert_eq!(done.code(), Some(1), "stopped on request");
    crate::common::assert_replays(&s, &tmp.path().join("r"));
}

#[test]
fn a_sweep_whose_instrument_never_answers_leaves_no_session_behind() {
    let tmp = tempfile::tempdir().unwrap();
    // A peer that hangs up at once: the link is gone before `get id` is answered.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for c in listener.incoming() {
            drop(c);
        }
    });
    let s = tmp.path().join("s");
    let o = sweep(&["--tcp", &addr, "--out", s.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("no session was created"), "{}", text(&o));
    assert!(!s.exists(), "{:?}", std::fs::read_dir(&s).map(|d| d.count()));
    // The name is free again.
    let o = sweep(&["--out", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn a_resume_uses_the_recorded_kind_of_link_and_measures_rows_deleted_from_a_complete_session() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut sim, addr) = crate::common::sim_on_tcp(&[]);
    let s = tmp.path().join("s");
    assert!(sweep(&["--tcp", &addr, "--out", s.to_str().unwrap()]).status.success());
    delete_rows(&s, 3);
    let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("measured over tcp {addr}")) && text(&o).contains("--tcp ADDR"),
        "{}",
        text(&o)
    );
    let o = gonio()
        .args(["sweep", "--tcp", &addr, "--resume"])
        .arg(&s)
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("33 of its 36 rows are on disk"), "{}", text(&o));
    assert_eq!(data_rows(&s), 36);
    let manifest = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
    assert_eq!(
        manifest.matches(&format!("link = \"tcp {addr}\"")).count(),
        3,
        "{manifest}"
    );
}

#[test]
fn a_simulated_resume_keeps_the_recorded_simulator_and_repairs_a_torn_transcript() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("sim.toml");
    std::fs::write(&cfg, "seed = 5\n[sample]\nmodel = \"silk-ward\"\nk = 0.93\n").unwrap();
    let s = tmp.path().join("s");
    let o = sweep(&["--sim-config", cfg.to_str().unwrap(), "--out", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    delete_rows(&s, 2);
    // A power cut in the middle of a transcript line.
    let t = s.join("transcript.log");
    let mut body = std::fs::read(&t).unwrap();
    body.extend_from_slice(b"2026-12-16T10:00:00.000000Z     9.000000 > /01 0 4");
    std::fs::write(&t, body).unwrap();
    let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let manifest: toml::Table = std::fs::read_to_string(s.join("manifest.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let runs = manifest["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert_eq!(run["sim"]["sample"]["k"].as_float(), Some(0.93), "{run}");
        assert!(run["link"].as_str().unwrap().starts_with("built-in simulator, seed 5"));
    }
    let body = std::fs::read_to_string(&t).unwrap();
    assert!(
        !body.contains("/01 0 4#"),
        "the torn line was cut before the next run's header"
    );
    assert_eq!(body.matches("\n# run started").count(), 2);
    gonio::protocol::transcript::Transcript::parse(&body).unwrap();
}

#[test]
fn a_resume_refuses_a_row_whose_angle_is_not_a_finite_number_naming_its_line() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    assert!(sweep(&["--out", s.to_str().unwrap()]).status.success());
    let path = s.join("measurements.csv");
    let body = std::fs::read_to_string(&path).unwrap();
    let header = body.lines().position(|l| l.starts_with("seq,")).unwrap();
    let cols: Vec<&str> = body.lines().nth(header).unwrap().split(',').collect();
    let inc = cols.iter().position(|c| *c == "pos_inc_deg").unwrap();
    let mut lines: Vec<String> = body.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[header + 5].split(',').map(String::from).collect();
    cells[inc] = "NaN".into();
    lines[header + 5] = cells.join(",");
    lines.truncate(header + 10);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let want = format!(
        "measurements.csv:{}: pos_inc_deg is \"NaN\", not a finite number",
        header + 6
    );
    assert!(text(&o).contains(&want), "{}", text(&o));
}

#[test]
fn a_resume_refuses_a_damaged_transcript_or_cell_naming_its_line_and_appends_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    assert!(sweep(&["--out", s.to_str().unwrap()]).status.success());
    delete_rows(&s, 2);
    let t = s.join("transcript.log");
    let good = std::fs::read_to_string(&t).unwrap();
    let mut lines: Vec<&str> = good.lines().collect();
    lines[99] = "garbage line";
    std::fs::write(&t, lines.join("\n") + "\n").unwrap();
    let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("transcript.log:100:"), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(&t).unwrap().lines().count(),
        lines.len(),
        "nothing appended"
    );
    std::fs::write(&t, &good).unwrap();
    // A damaged number in a column the resume does not match points by.
    let m = s.join("measurements.csv");
    let body = std::fs::read_to_string(&m).unwrap();
    let n = body.lines().count();
    let last = body.lines().last().unwrap();
    let mut cells: Vec<&str> = last.split(',').collect();
    let y = cells.len() - 1;
    cells[y] = "abc";
    let damaged = body.replace(last, &cells.join(","));
    std::fs::write(&m, damaged).unwrap();
    let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("measurements.csv:{n}:")) && text(&o).contains("\"abc\""),
        "{}",
        text(&o)
    );
}

#[test]
fn a_replay_refused_for_its_options_leaves_no_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean");
    let o = gonio()
        .arg("replay")
        .arg(&golden)
        .arg("--out")
        .arg(&out)
        .args(["--fit", "bogus"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!out.exists());
}
