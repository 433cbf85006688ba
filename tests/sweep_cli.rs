//! `gonio sweep` as a process: killed and resumed, and every kind of bad input.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

/// (orientation, nominal inc, nominal rcv) → (seq, brdf_Y_sr, u_beta_rel) of every data row.
fn rows(path: &Path) -> BTreeMap<(i64, i64, i64), (u64, f64, f64)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (cs, co, ci, cr, cy, cu) = (
        col("seq"),
        col("orientation_deg"),
        col("pos_inc_deg"),
        col("pos_rcv_deg"),
        col("brdf_Y_sr"),
        col("u_beta_rel"),
    );
    let mut out = BTreeMap::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        let key = (num(co).round() as i64, num(ci).round() as i64, num(cr).round() as i64);
        let prev = out.insert(key, (f[cs].parse().unwrap(), num(cy), num(cu)));
        assert!(prev.is_none(), "{key:?} measured twice");
    }
    out
}

fn data_rows(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| {
        t.lines().filter(|l| !l.starts_with('#')).count().saturating_sub(1)
    })
}

#[test]
fn a_killed_sweep_resumes_to_the_same_points_as_an_uninterrupted_one() {
    let base = tempfile::tempdir().unwrap();
    let full_dir = base.path().join("full");
    let st = gonio()
        .args(["sweep", "--seed", "9", "--out"])
        .arg(&full_dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let full = rows(&full_dir.join("measurements.csv"));
    assert_eq!(full.len(), 1146);
    for (k, kill_at) in [60usize, 470, 930].into_iter().enumerate() {
        let dir = base.path().join(format!("killed{k}"));
        let meas = dir.join("measurements.csv");
        let mut child = gonio()
            .args(["sweep", "--seed", "9", "--out"])
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        loop {
            assert!(
                child.try_wait().unwrap().is_none(),
                "the sweep finished before it could be killed"
            );
            if data_rows(&meas) >= kill_at {
                child.kill().unwrap(); // SIGKILL: no chance to tidy up
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        child.wait().unwrap();
        let before = std::fs::read(&meas).unwrap();
        let intact = &before[..before.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1)];
        let kept = rows(&meas).len();
        let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let after = std::fs::read(&meas).unwrap();
        assert!(after.starts_with(intact), "rows written before the kill changed");
        let resumed = rows(&meas);
        assert_eq!(
            resumed.keys().collect::<Vec<_>>(),
            full.keys().collect::<Vec<_>>(),
            "same points, none missing, none twice"
        );
        for (key, (seq, y, u)) in &resumed {
            let (_, y0, _) = full[key];
            if *seq as usize > kept {
                // Measured after the resume, with fresh references: equal within the counting noise.
                assert!((y - y0).abs() <= y0 * (7.0 * u + 0.003), "{key:?}: {y} vs {y0} (u {u})");
            }
        }
        let manifest = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
        assert!(
            manifest.contains("status = \"complete\"") && manifest.contains("killed, crashed or lost power"),
            "{manifest}"
        );
        let raw = std::fs::read_to_string(dir.join("raw.csv")).unwrap();
        let samples = raw.lines().filter(|l| l.split(',').nth(1) == Some("sample")).count();
        assert!(
            (1146..=1147).contains(&samples),
            "one raw row per point (and at most one orphan): {samples}"
        );
    }
}

fn plan_with(toml: &str) -> std::process::Output {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sweep.toml");
    std::fs::write(&path, toml).unwrap();
    gonio().args(["plan", "--config"]).arg(&path).output().unwrap()
}

#[test]
fn angles_outside_the_travel_exit_2_naming_the_key() {
    let out = plan_with("[geometry]\nincidence_deg = [30.0, 88.0]\n");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("geometry.incidence_deg") && err.contains("88"), "{err}");
}

#[test]
fn adaptive_settings_out_of_their_domain_exit_2_naming_file_line_and_key() {
    for (toml, line, key, says) in [
        (
            "[adaptive]\nenabled = true\nmodels = [\"silk-ward\", \"nope\"]\n",
            3,
            "adaptive.models",
            "unknown model \"nope\"",
        ),
        ("[adaptive]\n\nbatch = 0\n", 3, "adaptive.batch", "[1, 1000], not 0"),
        (
            "[adaptive]\ntarget_rel_uncertainty = 2.0\n",
            2,
            "adaptive.target_rel_uncertainty",
            "not 2",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sweep.toml");
        std::fs::write(&path, toml).unwrap();
        let out = gonio().args(["plan", "--config"]).arg(&path).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("{}:{line}:", path.display()))
                && err.contains(&format!("`{key}`"))
                && err.contains(says),
            "{err}"
        );
    }
}

#[test]
fn a_plan_with_only_occluded_points_exits_2() {
    let out = plan_with("[geometry]\nincidence_deg = [20.0]\nview_deg = [-20.0, -18.0]\norientation_deg = [0.0]\n");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("too close to the source"));
}

#[test]
fn plan_reports_counts_skipped_points_and_the_saving() {
    let out = gonio().arg("plan").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("total        1146 points"), "{text}");
    assert!(
        text.contains("skipped      69 occluded") && text.contains("0/0"),
        "{text}"
    );
    assert!(text.contains("saves"), "{text}");
}

#[test]
fn a_missing_serial_port_exits_3_and_creates_no_session() {
    let dir = tempfile::tempdir().unwrap();
    let out = gonio()
        .args(["sweep", "--port", "/dev/gonio-absent", "--out"])
        .arg(dir.path().join("s"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/dev/gonio-absent"));
    assert!(!dir.path().join("s").exists());
}

#[test]
fn an_output_directory_that_cannot_be_made_exits_2() {
    let out = gonio()
        .args(["sweep", "--out", "/proc/gonio/session"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/proc/gonio/session"));
}

#[test]
fn a_full_disk_stops_the_sweep_with_exit_3() {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("s");
    std::fs::create_dir(&s).unwrap();
    // Every write to /dev/full fails with "no space left on device".
    std::os::unix::fs::symlink("/dev/full", s.join("raw.csv")).unwrap();
    let out = gonio().args(["sweep", "--out"]).arg(&s).output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .to_lowercase()
            .contains("no space left"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn resume_refuses_complete_newer_and_corrupt_sessions_clearly() {
    let base = tempfile::tempdir().unwrap();
    let dir = base.path().join("s");
    assert!(
        gonio()
            .args(["sweep", "--out"])
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .unwrap()
            .success()
    );
    let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("complete"));

    let manifest = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&manifest)
        .unwrap()
        .replace("status = \"complete\"", "status = \"interrupted\"");
    std::fs::write(&manifest, &text).unwrap();
    let meas = dir.join("measurements.csv");
    let good = std::fs::read_to_string(&meas).unwrap();
    let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
    lines[20] = lines[20].replacen(",0.000,", ",zero,", 1);
    std::fs::write(&meas, lines.join("\n") + "\n").unwrap();
    let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("measurements.csv:21:") && err.contains("orientation_deg"),
        "{err}"
    );

    std::fs::write(&meas, good.replacen("# version: 1.0", "# version: 2.0", 1)).unwrap();
    let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("newer than this gonio reads"));

    std::fs::remove_file(dir.join("raw.csv")).unwrap();
    let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("raw.csv: missing"));
}

/// Waits (polling the file) until the session has at least `n` rows; fails if `child` ends first.
fn wait_rows(child: &mut std::process::Child, meas: &Path, n: usize) {
    while data_rows(meas) < n {
        assert!(child.try_wait().unwrap().is_none(), "the sweep ended before {n} rows");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn ctrl_c_stops_after_the_current_point_parks_and_leaves_a_session_that_resumes() {
    let base = tempfile::tempdir().unwrap();
    let dir = base.path().join("s");
    let meas = dir.join("measurements.csv");
    let mut child = gonio()
        .args(["sweep", "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_rows(&mut child, &meas, 200);
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "sending SIGINT");
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gonio sweep --resume"));
    let text = std::fs::read_to_string(&meas).unwrap();
    assert!(text.ends_with('\n'), "the last row is whole");
    let manifest = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
    assert!(
        manifest.contains("status = \"interrupted\"") && manifest.contains("stopped on request"),
        "{manifest}"
    );
    // The replay stops where the recorded run saw the request, and parks as it did.
    crate::common::assert_replays(&dir, &base.path().join("r"));
    let st = gonio()
        .args(["sweep", "--resume"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(rows(&meas).len(), 1146);
}

#[test]
fn a_vanished_instrument_stops_the_sweep_with_every_finished_row_on_disk() {
    let base = tempfile::tempdir().unwrap();
    let fast = base.path().join("sim.toml");
    std::fs::write(&fast, "[lamp]\nwarmup_s = 0.0\n").unwrap();
    let serve = || crate::common::sim_on_tcp(&["--config".as_ref(), fast.as_os_str()]);
    let (mut sim, addr) = serve();
    let dir = base.path().join("s");
    let meas = dir.join("measurements.csv");
    let mut sweep = gonio()
        .args(["sweep", "--tcp", &addr, "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_rows(&mut sweep, &meas, 150);
    sim.kill().unwrap(); // the instrument is gone: unplugged, powered off
    sim.wait().unwrap();
    let out = sweep.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    // Depending on the moment, the loss shows as the stream ending or as a reset connection.
    assert!(
        (err.contains("connection to the instrument closed") || err.contains("transport failed"))
            && err.contains("--resume"),
        "{err}"
    );
    let before = rows(&meas);
    assert!(before.len() >= 150);
    assert!(std::fs::read_to_string(&meas).unwrap().ends_with('\n'));
    let (mut sim, addr) = serve();
    let st = gonio()
        .args(["sweep", "--tcp", &addr, "--resume"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    sim.kill().unwrap();
    sim.wait().unwrap();
    assert!(st.success());
    let after = rows(&meas);
    assert_eq!(after.len(), 1146);
    for (k, v) in &before {
        assert_eq!(after[k], *v, "a finished row changed");
    }
}

/// An adaptive plan that runs a few rounds on the default (woven) sample: `silk-ward`
/// does not fit it, so the rounds fill the grid by residual until the point budget.
const ADAPTIVE_PLAN: &str =
    "[adaptive]\nenabled = true\nmodels = [\"silk-ward\"]\nmax_points = 129\nbatch = 12\nrestarts = 2\n";

/// A simulator without noise or drift: a point measured after a resume reads what it
/// would have read in an uninterrupted run.
const QUIET_SIM: &str = "[detector]\nread_noise = 0.0\nelectrons_per_count = 1e6\ndark_rate = 0.0\n\
    [lamp]\nflicker = 0.0\ndrift_per_hour = 0.0\nwarmup_depth = 0.0\n[motion]\nreadback_sigma_deg = 0.0\n";

/// The chosen points of `adaptive.csv` (round, order, orientation, incidence, view, reason).
fn chosen(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("adaptive.csv"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').take(6).collect::<Vec<_>>().join(","))
        .collect()
}

#[test]
fn an_adaptive_sweep_without_a_budget_measures_the_rest_of_the_grid_in_one_pass_once_no_model_fits() {
    // Without `max_points`, nothing stops the sweep before the grid's end: once
    // silk-ward is seen not to fit the fabric, the rest follows the coarse pass at once.
    let base = tempfile::tempdir().unwrap();
    let plan = base.path().join("plan.toml");
    std::fs::write(&plan, ADAPTIVE_PLAN.replace("max_points = 129\n", "")).unwrap();
    let dir = base.path().join("s");
    let out = gonio()
        .args(["sweep", "--config"])
        .arg(&plan)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(rows(&dir.join("measurements.csv")).len(), 1146);
    let picks = chosen(&dir);
    assert_eq!(picks.len(), 1146);
    assert!(
        picks[..81]
            .iter()
            .all(|p| p.starts_with("0,") && p.ends_with(",coarse")),
        "{picks:?}"
    );
    assert!(
        picks[81..].iter().all(|p| p.starts_with("1,") && p.ends_with(",rest")),
        "{picks:?}"
    );
    let log = std::fs::read_to_string(dir.join("adaptive.csv")).unwrap();
    assert!(
        log.contains(
            "# round 1: no model fits within the noise, and no budget can stop the sweep before the grid's end"
        ),
        "{log}"
    );
    let manifest = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
    assert!(manifest.contains("every point of the grid is measured"), "{manifest}");
}

#[test]
fn a_killed_adaptive_sweep_resumes_to_the_points_an_uninterrupted_one_chooses() {
    let base = tempfile::tempdir().unwrap();
    let (plan, sim) = (base.path().join("plan.toml"), base.path().join("sim.toml"));
    std::fs::write(&plan, ADAPTIVE_PLAN).unwrap();
    std::fs::write(&sim, QUIET_SIM).unwrap();
    let sweep = |dir: &Path| {
        let mut c = gonio();
        c.arg("sweep")
            .arg("--config")
            .arg(&plan)
            .arg("--sim-config")
            .arg(&sim)
            .arg("--out")
            .arg(dir);
        c.stdout(Stdio::null()).stderr(Stdio::null());
        c
    };
    let said = gonio().args(["plan", "--config"]).arg(&plan).output().unwrap();
    let said = String::from_utf8_lossy(&said.stdout);
    assert!(
        said.contains("a coarse pass of 81 points") && said.contains("or at 129 points"),
        "{said}"
    );
    let full_dir = base.path().join("full");
    assert!(sweep(&full_dir).status().unwrap().success());
    let full = rows(&full_dir.join("measurements.csv"));
    assert_eq!(full.len(), 129);
    let picks = chosen(&full_dir);
    assert_eq!(picks.len(), 129);
    assert!(
        picks[0].ends_with(",coarse") && picks[128].ends_with(",residual"),
        "{picks:?}"
    );
    let manifest = std::fs::read_to_string(full_dir.join("manifest.toml")).unwrap();
    assert!(
        manifest.contains("adaptive sweep stopped: the point budget is spent"),
        "{manifest}"
    );
    // Killed in the coarse pass, and in the middle of round 2 (points 94–105).
    for (k, kill_at) in [40usize, 99].into_iter().enumerate() {
        let dir = base.path().join(format!("killed{k}"));
        let meas = dir.join("measurements.csv");
        let mut child = sweep(&dir).spawn().unwrap();
        loop {
            assert!(
                child.try_wait().unwrap().is_none(),
                "the sweep finished before it could be killed"
            );
            if data_rows(&meas) >= kill_at {
                child.kill().unwrap();
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        child.wait().unwrap();
        let kept = rows(&meas).len();
        assert!(kept < 129, "{kept}");
        let out = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let resumed = rows(&meas);
        assert_eq!(
            resumed.keys().collect::<Vec<_>>(),
            full.keys().collect::<Vec<_>>(),
            "killed at {kept}"
        );
        assert_eq!(chosen(&dir), picks, "killed at {kept}");
        let again = gonio().args(["sweep", "--resume"]).arg(&dir).output().unwrap();
        assert!(
            String::from_utf8_lossy(&again.stderr).contains("is complete"),
            "{}",
            String::from_utf8_lossy(&again.stderr)
        );
    }
}
