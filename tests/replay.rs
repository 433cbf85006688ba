//! `gonio replay`: recorded sessions reproduce byte for byte, tampering is caught and named,
//! bad sessions are refused clearly, and re-processing recomputes colour from the raw counts.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions").join(name)
}

fn replay(session: &Path, out: &Path) -> Output {
    gonio()
        .arg("replay")
        .arg(session)
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

/// A copy of golden session `name` in a temporary directory.
fn copy_of(name: &str, tmp: &Path) -> PathBuf {
    let to = tmp.join(name);
    std::fs::create_dir_all(&to).unwrap();
    for f in ["manifest.toml", "measurements.csv", "raw.csv", "transcript.log"] {
        std::fs::copy(data(name).join(f), to.join(f)).unwrap();
    }
    to
}

#[test]
fn the_golden_sessions_replay_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    // `tcp` and `pty` were measured in real time over a real link (TCP, a pseudo-terminal).
    for name in ["clean", "faulty-wire", "faulty-resumed", "tcp", "pty"] {
        let out = replay(&data(name), &tmp.path().join(format!("{name}.replay")));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{name}: {}{}",
            text,
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(text.contains("identical measurements.csv (36 rows)"), "{text}");
    }
}

/// `gonio sweep` of the small golden plan into `out`, with `args` added.
fn sweep_small(args: &[&str], out: &Path) -> std::process::ExitStatus {
    gonio()
        .arg("sweep")
        .args(args)
        .arg("--config")
        .arg(data("small-plan.toml"))
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap()
}

#[test]
fn a_freshly_recorded_session_reproduces_timestamps_included() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    assert!(sweep_small(&["--seed", "21"], &s).success());
    let r = tmp.path().join("r");
    assert!(replay(&s, &r).status.success());
    assert_eq!(
        std::fs::read(s.join("measurements.csv")).unwrap(),
        std::fs::read(r.join("measurements.csv")).unwrap()
    );
}

/// A session measured in real time over TCP (the replay's clock is virtual) reproduces:
/// rows are dated from the wire, not from the program's own clock. (The golden `tcp`
/// session adds wire faults, whose real-time time-outs would make this test slow.)
#[test]
fn a_session_measured_over_tcp_reproduces_timestamps_included() {
    let tmp = tempfile::tempdir().unwrap();
    let (mut sim, addr) = crate::common::sim_on_tcp(&[]);
    let s = tmp.path().join("s");
    let st = sweep_small(&["--tcp", &addr], &s);
    let _ = sim.kill();
    let _ = sim.wait();
    assert!(st.success());
    let out = replay(&s, &tmp.path().join("r"));
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Over a real link a duplicated reply can trickle in as fragments that the host
/// flushes just before its next command; the replay serves them before that
/// command, as the host read them. (Half of these seeds diverged when the replay
/// held each fragment back to its recorded time.)
#[test]
fn sessions_over_tcp_with_duplicated_and_split_replies_reproduce() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("sim.toml");
    std::fs::write(&cfg, "[faults]\nduplicate = 0.15\nsplit = 0.1\n").unwrap();
    for seed in ["2", "4", "5"] {
        let (mut sim, addr) =
            crate::common::sim_on_tcp(&["--seed".as_ref(), seed.as_ref(), "--config".as_ref(), cfg.as_os_str()]);
        let s = tmp.path().join(format!("s{seed}"));
        let st = sweep_small(&["--tcp", &addr], &s);
        let _ = sim.kill();
        let _ = sim.wait();
        assert!(st.success(), "seed {seed}");
        crate::common::assert_replays(&s, &tmp.path().join(format!("r{seed}")));
    }
}

/// A sweep killed (SIGKILL) and never resumed replays as far as it got: the rows it
/// finished, its transcript up to the kill.
#[test]
fn a_killed_session_that_was_never_resumed_replays_as_far_as_it_got() {
    let tmp = tempfile::tempdir().unwrap();
    for (k, rows) in [40usize, 300].into_iter().enumerate() {
        let s = tmp.path().join(format!("s{k}"));
        let meas = s.join("measurements.csv");
        let mut child = gonio()
            .args(["sweep", "--out"])
            .arg(&s)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        while std::fs::read_to_string(&meas).map_or(0, |t| t.lines().count()) < rows + 15 {
            assert!(child.try_wait().unwrap().is_none(), "the sweep ended before the kill");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        crate::common::assert_replays(&s, &tmp.path().join(format!("r{k}")));
    }
}

/// Keeps the lines of `path` that `keep` (given the line) accepts.
fn keep_lines(path: &Path, mut keep: impl FnMut(&str) -> bool) {
    let text = std::fs::read_to_string(path).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| keep(l)).collect();
    std::fs::write(path, kept.join("\n") + "\n").unwrap();
}

#[test]
fn a_run_killed_between_a_fetched_scan_and_its_row_replays_as_it_ended() {
    let tmp = tempfile::tempdir().unwrap();
    let s = copy_of("clean", tmp.path());
    // The files as a SIGKILL would leave them just after the 10th sample's scan reached the
    // transcript and before its raw counts and its row reached the CSV files.
    let raw = std::fs::read_to_string(s.join("raw.csv")).unwrap();
    let fetches = raw
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .position(|l| l.starts_with("10,sample,"))
        .unwrap();
    let mut seen = 0;
    keep_lines(&s.join("raw.csv"), |l| {
        let row = !l.starts_with('#') && !l.starts_with("id,");
        seen += usize::from(row);
        !row || seen <= fetches
    });
    keep_lines(&s.join("measurements.csv"), |l| {
        l.split(',')
            .next()
            .unwrap()
            .parse::<u64>()
            .ok()
            .is_none_or(|seq| seq < 10)
    });
    let (mut scans, mut done) = (0, false);
    keep_lines(&s.join("transcript.log"), |l| {
        let keep = !done;
        scans += usize::from(l.contains(" > ") && l.contains(" get scan:"));
        // The fetch ends with the reply's final `@` line.
        done |= scans == fetches + 1 && l.contains(" < @");
        keep
    });
    let mut m: toml::Table = std::fs::read_to_string(s.join("manifest.toml"))
        .unwrap()
        .parse()
        .unwrap();
    m.insert("status".into(), "running".into());
    m.insert("points_measured".into(), 0.into());
    let run = m["runs"].as_array_mut().unwrap()[0].as_table_mut().unwrap();
    run.remove("ended");
    run.remove("ended_because");
    run.insert("measured".into(), 0.into());
    std::fs::write(s.join("manifest.toml"), toml::to_string(&m).unwrap()).unwrap();

    let resumed = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let m: toml::Table = std::fs::read_to_string(s.join("manifest.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(m["runs"][0]["measured"].as_integer(), Some(9), "{m}");
    // The first run's transcript holds a reply whose row was never written; the replay stops there too.
    let out = replay(&s, &tmp.path().join("r"));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("identical measurements.csv (36 rows)"), "{text}");
}

fn tamper(name: &str, change: impl Fn(&mut Vec<String>)) -> (String, i32) {
    let tmp = tempfile::tempdir().unwrap();
    let s = copy_of(name, tmp.path());
    let path = s.join("transcript.log");
    let mut lines: Vec<String> = std::fs::read_to_string(&path)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    change(&mut lines);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let out = replay(&s, &tmp.path().join("r"));
    (
        String::from_utf8_lossy(&out.stderr).to_string(),
        out.status.code().unwrap_or(-1),
    )
}

fn index_of(lines: &[String], pat: &str, skip: usize) -> usize {
    lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains(pat))
        .nth(skip)
        .map(|(i, _)| i)
        .unwrap()
}

#[test]
fn a_changed_reply_digit_is_caught_and_located() {
    let (err, code) = tamper("clean", |l| {
        let i = index_of(l, "OK IDLE -- 30", 3);
        l[i] = l[i].replacen("OK IDLE -- 30", "OK IDLE -- 31", 1);
    });
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("diverged at transcript entry") && err.contains("recorded:") && err.contains("it affects row"),
        "{err}"
    );
}

#[test]
fn a_missing_line_is_caught_and_located() {
    let (err, code) = tamper("clean", |l| {
        let i = index_of(l, " < !01 0 IDLE", 5);
        l.remove(i);
    });
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("diverged at transcript entry"), "{err}");
}

#[test]
fn an_extra_command_is_caught_and_located() {
    let (err, code) = tamper("clean", |l| {
        let i = index_of(l, " > /01 0", 10);
        let extra = l[i].replacen("> /01 0", "> /01 0 99 get pos:00\\n#", 1);
        l.insert(i, extra);
    });
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("diverged at transcript entry"), "{err}");
}

#[test]
fn a_truncated_transcript_is_caught_where_it_ends() {
    let (err, code) = tamper("clean", |l| l.truncate(l.len() / 2));
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("recording ends here") || err.contains("diverged"), "{err}");
}

#[test]
fn a_corrupt_transcript_line_is_named() {
    let (err, code) = tamper("clean", |l| l[40] = "not a transcript line".into());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("transcript.log:41:"), "{err}");
}

#[test]
fn a_newer_format_and_a_missing_file_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let s = copy_of("clean", tmp.path());
    let m = s.join("manifest.toml");
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(&m, text.replacen("version = \"1.0\"", "version = \"2.1\"", 1)).unwrap();
    let out = replay(&s, &tmp.path().join("r1"));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("manifest.toml: format gonio-session version 2.1 is newer"));
    std::fs::write(&m, text).unwrap();
    std::fs::remove_file(s.join("raw.csv")).unwrap();
    let out = replay(&s, &tmp.path().join("r2"));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("raw.csv: missing"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn reprocessing_with_the_session_settings_reproduces_its_rows_and_other_settings_change_only_colour() {
    let tmp = tempfile::tempdir().unwrap();
    let same = tmp.path().join("same");
    let out = gonio()
        .arg("replay")
        .arg(data("clean"))
        .args(["--reprocess", "--out"])
        .arg(&same)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p.join("measurements.csv"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(rows(&same), rows(&data("clean")));

    let cfg = tmp.path().join("a2.toml");
    std::fs::write(&cfg, "[colorimetry]\nilluminant = \"A\"\nobserver = \"2\"\n").unwrap();
    let other = tmp.path().join("a2");
    let out = gonio()
        .arg("replay")
        .arg(data("clean"))
        .args(["--reprocess", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&other)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (a, b) = (rows(&data("clean")), rows(&other));
    let header: Vec<&str> = a[0].split(',').collect();
    let (x, beta) = (
        header.iter().position(|h| *h == "X").unwrap(),
        header.iter().position(|h| *h == "beta_560nm").unwrap(),
    );
    for (ra, rb) in a.iter().zip(&b).skip(1) {
        let (fa, fb): (Vec<&str>, Vec<&str>) = (ra.split(',').collect(), rb.split(',').collect());
        assert_eq!(fa[beta], fb[beta], "β does not depend on the colorimetry");
        assert_ne!(fa[x], fb[x], "X does");
    }
    assert!(
        std::fs::read_to_string(other.join("measurements.csv"))
            .unwrap()
            .contains("# colorimetry: A/2°")
    );
}

#[test]
fn replay_fit_fits_the_events_the_replayed_sweep_emits() {
    let tmp = tempfile::tempdir().unwrap();
    let out = gonio()
        .arg("replay")
        .arg(data("clean"))
        .args(["--fit", "lambert,silk-ward", "--speed", "2000", "--out"])
        .arg(tmp.path().join("r"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ranking = std::fs::read_to_string(tmp.path().join("r/fit/ranking.csv")).unwrap();
    assert!(
        ranking.lines().nth(1).unwrap().starts_with("joint,1,silk-ward,"),
        "{ranking}"
    );
    // Each orientation was fitted while the (paced) replay went on, and still reproduced.
    let text = String::from_utf8(out.stdout).unwrap();
    let first = text.find("ψ 0° measured, fitted on 18 points: silk-ward").expect(&text);
    let second = text
        .find("ψ 90° measured, fitted on 18 points: silk-ward")
        .expect(&text);
    let reproduced = text.find("reproduced ").expect(&text);
    assert!(first < second && second < reproduced, "{text}");
    assert!(text.contains("2 orientations fitted while the replay ran"), "{text}");
}

#[test]
fn replay_speed_needs_fit_and_a_positive_factor() {
    let bad = |args: &[&str]| gonio().arg("replay").arg(data("clean")).args(args).output().unwrap();
    assert_eq!(bad(&["--speed", "10"]).status.code(), Some(2));
    let zero = bad(&["--fit", "lambert", "--speed", "0"]);
    assert_eq!(zero.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--speed must be a positive number"));
}

#[test]
fn an_adaptive_session_replays_byte_for_byte_with_the_same_rounds() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    crate::common::adaptive_session(&s, 110, 10, &["--seed", "4", "--fit", "lambert"]);
    let r = tmp.path().join("r");
    let out = gonio()
        .arg("replay")
        .arg(&s)
        .args(["--fit", "lambert", "--out"])
        .arg(&r)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The fits after the sweep and after its replay weigh the rows by their grid shares alike.
    let input = |d: &Path| {
        let text = std::fs::read_to_string(d.join("fit/summary.toml")).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        t["input"]["weights"].as_str().unwrap_or("none").to_string()
    };
    let swept = input(&s);
    assert!(swept.contains("share of the adaptive sweep's grid"), "{swept}");
    assert_eq!(swept, input(&r));
    for f in ["measurements.csv", "adaptive.csv"] {
        let (a, b) = (std::fs::read(s.join(f)).unwrap(), std::fs::read(r.join(f)).unwrap());
        assert!(a == b, "{f} differs");
    }
    let rounds = std::fs::read_to_string(s.join("adaptive.csv")).unwrap();
    assert!(
        rounds.contains("# round 3:") && rounds.contains("# stopped: the point budget is spent"),
        "{rounds}"
    );
}
