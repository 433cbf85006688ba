//! Rigs composed by instrument profiles, on their simulated devices: default-plan
//! sweeps end to end, replayed byte for byte, resumed after SIGKILL, and faults on
//! every port that change nothing measured.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// The two shipped rigs: Zaber + SMC100 + PR-655, and Zaber + SMC100 + Ocean.
const RIGS: [&str; 2] = ["lab-goniometer.toml", "zaber-smc100-ocean.toml"];

fn profile(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/instrument")
        .join(name)
}

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn sweep(rig: &str, out: &Path, extra: &[&str]) -> Output {
    let o = gonio()
        .args(["sweep", "--sim", "--instrument"])
        .arg(profile(rig))
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{rig}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn rows(session: &Path) -> Vec<String> {
    std::fs::read_to_string(session.join("measurements.csv"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(str::to_string)
        .collect()
}

/// Column `name` of a session's rows, as numbers.
fn column(session: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(session.join("measurements.csv")).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header.iter().position(|h| *h == name).unwrap();
    lines.map(|l| l.split(',').nth(i).unwrap().parse().unwrap()).collect()
}

/// A row's measured values: everything from the orientation on but the integration time
/// (a spectroradiometer's is the time its measurement took, which retries lengthen).
fn measured(row: &str) -> Vec<String> {
    let f: Vec<&str> = row.split(',').collect();
    f[2..13].iter().chain(&f[14..]).map(|s| s.to_string()).collect()
}

#[test]
fn default_plan_sweeps_on_both_simulated_rigs_replay_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    for rig in RIGS {
        let s = tmp.path().join(rig);
        let o = sweep(rig, &s, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        // No tilt axis, arms that cannot pass: the far side of the source is left out, and said.
        assert!(err.contains("points on the far side of the source left out"), "{err}");
        let rows = rows(&s);
        assert_eq!(rows.len(), 792, "{rig}");
        let transcript = std::fs::read_to_string(s.join("transcript.log")).unwrap();
        let p: toml::Table = std::fs::read_to_string(profile(rig)).unwrap().parse().unwrap();
        for name in p["controllers"].as_table().unwrap().keys() {
            assert!(
                transcript.contains(&format!(" [{name}] > ")),
                "{rig}: no entry of port {name}"
            );
        }
        let raw = std::fs::read_to_string(s.join("raw.csv")).unwrap();
        let radiometer = rig == "lab-goniometer.toml";
        assert_eq!(raw.contains("# signal: radiance"), radiometer, "{rig}");
        // A radiometer needs no darks; a spectrometer's are taken with the lamp off.
        assert_eq!(raw.lines().any(|l| l.contains(",dark,")), !radiometer, "{rig}");
        // β of the white-lit silk is a radiance factor, a fraction of the white's, at the specular.
        let spec = rows.iter().find(|r| r.contains(",45.000,45.000,")).unwrap();
        let beta_560: f64 = spec.split(',').nth(20 + 18).unwrap().parse().unwrap();
        assert!(beta_560 > 0.05 && beta_560 < 2.0, "{rig}: {spec}");
        crate::common::assert_replays(&s, &tmp.path().join(format!("{rig}.replay")));
    }
}

#[test]
fn faults_at_2_percent_on_every_port_measure_what_a_clean_run_does() {
    let tmp = tempfile::tempdir().unwrap();
    let faults = tmp.path().join("faults.toml");
    std::fs::write(&faults, "[faults]\ntimeout = 0.02\ngarble = 0.02\n").unwrap();
    // Whites are rechecked by the clock on the wall, as a drifting lamp needs, and
    // retries take time; with the recheck beyond the sweep both runs take the same whites.
    let plan = tmp.path().join("plan.toml");
    std::fs::write(&plan, "[references]\nwhite_recheck_s = 86400.0\n").unwrap();
    let plan = plan.to_str().unwrap();
    for rig in RIGS {
        let clean = tmp.path().join(format!("{rig}.clean"));
        let faulty = tmp.path().join(format!("{rig}.faulty"));
        sweep(rig, &clean, &["--config", plan]);
        sweep(
            rig,
            &faulty,
            &["--config", plan, "--sim-config", faults.to_str().unwrap()],
        );
        let transcript = std::fs::read_to_string(faulty.join("transcript.log")).unwrap();
        let (a, b) = (rows(&clean), rows(&faulty));
        assert_eq!(a.len(), b.len(), "{rig}");
        for (x, y) in a.iter().zip(&b) {
            let (x, y) = (measured(x), measured(y));
            for (p, q) in x.iter().zip(&y) {
                // A device that recovers from a fault is busy a little longer, and the lamp
                // drifts on (0.2 %/h): over the sweep a few seconds' drift may turn the last
                // of the PR-655's four significant digits, 1e-4 of a channel averaged from them.
                // Values near zero (a*, b*) carry it as a few units of their last printed digit.
                let last_digit = p.split_once('.').map_or(1.0, |(_, d)| 10f64.powi(-(d.len() as i32)));
                let same = match (p.parse::<f64>(), q.parse::<f64>()) {
                    (Ok(u), Ok(v)) if u.is_finite() => (u - v).abs() <= 3e-4 * u.abs() + 5.0 * last_digit,
                    _ => p == q,
                };
                assert!(same, "{rig}: {p} vs {q} in\n{x:?}\n{y:?}");
            }
        }
        assert!(transcript.len() > std::fs::read_to_string(clean.join("transcript.log")).unwrap().len());
        crate::common::assert_replays(&faulty, &tmp.path().join(format!("{rig}.replay")));
    }
}

#[test]
fn a_rig_sweep_killed_with_sigkill_resumes_on_its_recorded_rig_and_replays() {
    let tmp = tempfile::tempdir().unwrap();
    for rig in RIGS {
        let s = tmp.path().join(rig);
        let meas = s.join("measurements.csv");
        let mut child = gonio()
            .args(["sweep", "--sim", "--instrument"])
            .arg(profile(rig))
            .arg("--out")
            .arg(&s)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        while std::fs::read_to_string(&meas).map_or(0, |t| t.lines().count()) < 200 {
            assert!(
                child.try_wait().unwrap().is_none(),
                "{rig}: the sweep ended before the kill"
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        // The resume needs no --instrument: the run recorded its profile and simulator.
        let o = gonio().args(["sweep", "--resume"]).arg(&s).output().unwrap();
        assert!(o.status.success(), "{rig}: {}", String::from_utf8_lossy(&o.stderr));
        let rows = rows(&s);
        assert_eq!(rows.len(), 792, "{rig}");
        let m = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
        assert!(
            m.contains("status = \"complete\"") && m.matches("[[runs]]").count() == 2,
            "{m}"
        );
        crate::common::assert_replays(&s, &tmp.path().join(format!("{rig}.replay")));
    }
}

#[test]
fn a_profile_error_names_file_line_and_key_and_a_plan_beyond_the_axes_is_refused_before_moving() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(profile("lab-goniometer.toml")).unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, text.replace("address = 1", "address = 40")).unwrap();
    let o = gonio()
        .args(["sweep", "--sim", "--instrument"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let line = text.lines().position(|l| l == "address = 1").unwrap() + 1;
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("bad.toml:{line}:1: key `axes.rotation.address`")),
        "{err}"
    );

    let narrow = tmp.path().join("narrow.toml");
    std::fs::write(
        &narrow,
        text.replace("limits_deg = [-170.0, 170.0]", "limits_deg = [-10.0, 60.0]"),
    )
    .unwrap();
    let out = tmp.path().join("s");
    let o = gonio()
        .args(["sweep", "--sim", "--instrument"])
        .arg(&narrow)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("ψ from 0° to 90°") && err.contains("[-10, 60]"), "{err}");
    assert!(!out.exists(), "nothing is left behind");
}

/// A rig's simulators on pseudo-terminals (`gonio sim --instrument --pty`), killed when dropped.
struct PtyRig(std::process::Child);

impl Drop for PtyRig {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Serves `rig` on pseudo-terminals and writes the profile it prints (with their paths) to `to`.
fn serve_on_ptys(rig: &str, to: &Path) -> PtyRig {
    use std::io::BufRead;
    let mut child = gonio()
        .args(["sim", "--pty", "--instrument"])
        .arg(profile(rig))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut text = String::new();
    for line in out.lines() {
        let line = line.unwrap();
        if line.starts_with("# serving") {
            break;
        }
        text.push_str(&line);
        text.push('\n');
    }
    std::fs::write(to, text).unwrap();
    PtyRig(child)
}

#[test]
fn both_rigs_sweep_over_pseudo_terminals_in_real_time_and_replay_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    // Real time: a small plan (the default one is swept in memory above).
    let plan = tmp.path().join("plan.toml");
    std::fs::write(
        &plan,
        "[geometry]\nincidence_deg = [30.0]\nview_deg = [0.0, 40.0]\norientation_deg = [0.0]\n[exposure]\navg = 1\n",
    )
    .unwrap();
    for rig in RIGS {
        let printed = tmp.path().join(format!("pty-{rig}"));
        let _sim = serve_on_ptys(rig, &printed);
        let text = std::fs::read_to_string(&printed).unwrap();
        assert!(text.matches("port = \"/dev/pts/").count() == 3, "{text}");
        let s = tmp.path().join(rig);
        let mut child = gonio()
            .args(["sweep", "--instrument"])
            .arg(&printed)
            .arg("--config")
            .arg(&plan)
            .arg("--out")
            .arg(&s)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Whoever is at the rig presses Enter at each request (white in, lamp off and on).
        std::io::Write::write_all(&mut child.stdin.take().unwrap(), "\n".repeat(64).as_bytes()).unwrap();
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{rig}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(rows(&s).len(), 2, "{rig}");
        let m = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
        assert!(m.contains("link = \"rig ") && m.contains("serial /dev/pts/"), "{m}");
        crate::common::assert_replays(&s, &tmp.path().join(format!("{rig}.replay")));
    }
}

#[test]
fn one_off_commands_identify_home_move_and_measure_on_a_rig_and_on_gsp() {
    let p = profile("lab-goniometer.toml");
    let run = |args: &[&str]| {
        let o = gonio()
            .args(args)
            .arg("--instrument")
            .arg(&p)
            .arg("--sim")
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, out, err) = run(&["identify"]);
    assert_eq!(code, Some(0), "{err}");
    for device in ["stages", "turntable", "PR-655"] {
        assert!(out.contains(device), "{out}");
    }
    // A fresh rig is not homed: its positions are unknown, and said so.
    assert!(
        out.contains("positions     unknown") && out.contains("home it"),
        "{out}"
    );
    let (code, out, err) = run(&["home"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("θi 0.000°"), "{out}");
    // Each --sim command starts a fresh simulator: a move before homing is refused in words.
    let (code, _, err) = run(&["move", "--incidence", "30"]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("no reference position: home it"), "{err}");
    let (code, _, err) = run(&["move"]);
    assert_eq!(code, Some(2), "{err}");
    let (code, out, err) = run(&["measure"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.contains("nm,radiance_W_sr-1_m-2_nm-1") && out.lines().count() == 43,
        "{out}"
    );
    // The same commands on the built-in GSP simulator.
    let o = gonio().args(["measure", "--sim", "--int-ms", "50"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("nm,counts") && out.contains("integration 50 ms"),
        "{out}"
    );
    let o = gonio().args(["home", "--sim"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_rig_whose_ports_vanish_for_good_stops_cleanly_with_its_rows_on_disk_and_resumes_on_new_ports() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = three_point_plan(tmp.path());
    let rig = "lab-goniometer.toml";
    let first = tmp.path().join("first.toml");
    let sim = serve_on_ptys(rig, &first);
    // Ports that never come back are waited for 2 s, not the default 30.
    let text = std::fs::read_to_string(&first)
        .unwrap()
        .replace("reconnect_s = 30.0", "reconnect_s = 2.0");
    std::fs::write(&first, text).unwrap();
    let s = tmp.path().join("s");
    // Unplugged after the first row: every port of the rig goes at once.
    let child = sweep_until_first_row(&first, &plan, &s);
    drop(sim);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    // An instrument that vanishes: exit 3, every finished row on disk.
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("did not come back within 2 s") && err.contains("resumes with"),
        "{err}"
    );
    let kept = rows(&s).len();
    assert!((1..3).contains(&kept), "{kept} rows");
    // Plugged in again (new device paths): the resume names the new profile.
    let second = tmp.path().join("second.toml");
    let _sim = serve_on_ptys(rig, &second);
    let o = gonio()
        .args(["sweep", "--resume"])
        .arg(&s)
        .arg("--instrument")
        .arg(&second)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&s).len(), 3);
    crate::common::assert_replays(&s, &tmp.path().join("replay"));
}

fn rows_on_disk(session: &Path) -> usize {
    std::fs::read_to_string(session.join("measurements.csv")).map_or(0, |t| {
        t.lines().filter(|l| !l.starts_with('#')).count().saturating_sub(1)
    })
}

#[test]
fn plan_says_how_a_rig_passes_the_source_and_refuses_what_its_axes_cannot_reach() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = |profile: &Path| {
        let o = gonio().args(["plan", "--instrument"]).arg(profile).output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
        )
    };
    let (code, out) = plan(&profile("lab-goniometer.toml"));
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("total        792 points") && out.contains("342 points on the far side"),
        "{out}"
    );
    // Its estimate is the rig's own, by a dry run; GSP's timing is named beside it.
    assert!(
        out.contains("by a dry run of the plan on the rig's simulated devices")
            && out.contains("by the plan's [timing], for a GSP instrument: 0:11:20"),
        "{out}"
    );
    let text = std::fs::read_to_string(profile("lab-goniometer.toml")).unwrap();
    let passing = tmp.path().join("passing.toml");
    std::fs::write(
        &passing,
        text.replace(
            "occlusion_min_deg = 6.0",
            "occlusion_min_deg = 6.0\narms_can_pass = true",
        ),
    )
    .unwrap();
    let (code, out) = plan(&passing);
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("total        1134 points") && out.contains("moves pass the source straight"),
        "{out}"
    );
    // And sweeps so: a move across the source goes straight, not round it by a
    // tilt axis the rig lacks (which stopped the sweep at its first such move).
    let across = tmp.path().join("across.toml");
    std::fs::write(
        &across,
        "[geometry]\nincidence_deg = [30.0]\nview_deg = [-50.0, -10.0, 20.0]\norientation_deg = [0.0]\n[exposure]\navg = 1\n",
    )
    .unwrap();
    let s = tmp.path().join("across");
    let o = gonio()
        .args(["sweep", "--sim", "--seed", "1", "--instrument"])
        .arg(&passing)
        .arg("--config")
        .arg(&across)
        .arg("--out")
        .arg(&s)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&s).len(), 3);
    let narrow = tmp.path().join("narrow.toml");
    std::fs::write(
        &narrow,
        text.replace("limits_deg = [-90.0, 90.0]", "limits_deg = [-45.0, 45.0]"),
    )
    .unwrap();
    let (code, out) = plan(&narrow);
    assert_eq!(code, Some(2), "{out}");
    assert!(
        out.contains("θi from 0° to 60° but axes.incidence reaches only [-45, 45]"),
        "{out}"
    );
}

#[test]
fn a_port_unplugged_and_plugged_back_mid_sweep_is_waited_for_rehomed_and_the_sweep_goes_on() {
    use gonio::instrument::profile::Profile;
    use gonio::instrument::simulate;
    use gonio::sim::rig::{DeviceFaults, SimDevice, serve_device};
    use gonio::sim::{SimConfig, pty};

    let tmp = tempfile::tempdir().unwrap();
    let mut p: Profile = gonio::config::load(&profile("lab-goniometer.toml")).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let _in_rt = rt.enter();
    let (cfg, faults) = (SimConfig::default(), DeviceFaults::default());
    let (bench, devices) = simulate::simulators(&p, &cfg, &faults);
    let origin = tokio::time::Instant::now();
    // Each controller on a pty behind a fixed path, as udev names a USB adapter.
    let plug = |dev: Box<dyn SimDevice>, link: &Path| {
        let pty = pty::open().unwrap();
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&pty.path, link).unwrap();
        rt.spawn(async move {
            let pty = pty;
            let mut dev = dev;
            let _ = serve_device(&mut *dev, origin, pty.master).await;
        })
    };
    let mut served = std::collections::BTreeMap::new();
    for (name, dev) in devices {
        let link = tmp.path().join(format!("tty-{name}"));
        served.insert(name.clone(), plug(dev, &link));
        p.controllers.get_mut(&name).unwrap().port = Some(link.display().to_string());
    }
    let rig = tmp.path().join("rig.toml");
    std::fs::write(&rig, toml::to_string(&p).unwrap()).unwrap();
    let plan = three_point_plan(tmp.path());
    let s = tmp.path().join("s");
    let child = sweep_until_first_row(&rig, &plan, &s);
    // The turntable's USB adapter is pulled, and plugged back a second later: a
    // controller just powered on, not referenced, at the same path.
    let link = tmp.path().join("tty-turntable");
    served.remove("turntable").unwrap().abort();
    std::fs::remove_file(&link).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let fresh = simulate::simulator(&p, "turntable", &cfg, &faults, &bench).unwrap();
    let _back = plug(fresh, &link);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(rows(&s).len(), 3, "{err}");
    let transcript = std::fs::read_to_string(s.join("transcript.log")).unwrap();
    assert!(transcript.contains("# port turntable lost\n") && transcript.contains("# port turntable back\n"));
    // The re-plugged controller was homed again before the sweep went on.
    let back = transcript.find("# port turntable back").unwrap();
    assert!(transcript[..back].rfind("[turntable] > 1OR").unwrap() > transcript.find("# port turntable lost").unwrap());
    crate::common::assert_replays(&s, &tmp.path().join("replay"));
}

/// `gonio sweep --instrument PROFILE --config PLAN --out S` started, once its first row is on disk.
fn sweep_until_first_row(profile: &Path, plan: &Path, s: &Path) -> std::process::Child {
    let mut child = gonio()
        .args(["sweep", "--instrument"])
        .arg(profile)
        .arg("--config")
        .arg(plan)
        .arg("--out")
        .arg(s)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while rows_on_disk(s) < 1 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before its first row"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child
}

/// A plan of three views at θi 30°, ψ 0°, one exposure each, written in `dir`.
fn three_point_plan(dir: &Path) -> PathBuf {
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "[geometry]\nincidence_deg = [30.0]\nview_deg = [0.0, 20.0, 40.0]\norientation_deg = [0.0]\n[exposure]\navg = 1\n",
    )
    .unwrap();
    plan
}

/// The time of a transcript's last entry, on the instrument's clock.
fn instrument_s(session: &Path) -> f64 {
    std::fs::read_to_string(session.join("transcript.log"))
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        .fold(0.0, f64::max)
}

#[test]
fn a_rig_fetching_during_the_move_measures_what_it_does_moving_in_turn_sooner_and_replays() {
    let tmp = tempfile::tempdir().unwrap();
    let off = tmp.path().join("off.toml");
    std::fs::write(&off, "[pipeline]\nrigs = false\n").unwrap();
    let rig = "lab-goniometer.toml";
    let during = tmp.path().join("during");
    let in_turn = tmp.path().join("in-turn");
    sweep(rig, &during, &["--seed", "1"]);
    sweep(rig, &in_turn, &["--seed", "1", "--config", off.to_str().unwrap()]);
    let (a, b) = (rows(&during), rows(&in_turn));
    assert_eq!(a.len(), 792);
    // A radiance's counting uncertainty is that of the counts its adaptive
    // exposure gave (read as counts, the radiances made it some 30 000 %).
    let u = column(&during, "u_beta_rel");
    assert!(u.iter().all(|u| (0.001..0.02).contains(u)), "{u:?}");
    let differing = a.iter().zip(&b).filter(|(x, y)| measured(x) != measured(y)).count();
    assert_eq!(differing, 0, "rows measured differently");
    // `M0` (then `D5` during the move) where it overlapped; `M5` only otherwise.
    let m0 = |s: &Path| {
        let t = std::fs::read_to_string(s.join("transcript.log")).unwrap();
        let lines: Vec<&str> = t.lines().filter(|l| l.contains(" [radiometer] > ")).collect();
        lines
            .windows(2)
            .filter(|w| w[0].ends_with("> M") && w[1].ends_with("> 0"))
            .count()
    };
    assert!(m0(&during) > 700, "{}", m0(&during));
    assert_eq!(m0(&in_turn), 0);
    let (t_during, t_in_turn) = (instrument_s(&during), instrument_s(&in_turn));
    assert!(t_during < t_in_turn, "{t_during} s against {t_in_turn} s");
    // `gonio plan` estimates each by a dry run on the same simulated devices: to the second.
    for (t, config) in [(t_during, None), (t_in_turn, Some(&off))] {
        let mut plan = gonio();
        plan.args(["plan", "--instrument"]).arg(profile(rig));
        if let Some(c) = config {
            plan.arg("--config").arg(c);
        }
        let out = String::from_utf8(plan.output().unwrap().stdout).unwrap();
        let hms = out
            .lines()
            .find_map(|l| l.strip_prefix("estimate     "))
            .and_then(|l| l.split_whitespace().next())
            .unwrap_or_else(|| panic!("no estimate in {out}"));
        let s = hms.split(':').fold(0.0, |a, x| a * 60.0 + x.parse::<f64>().unwrap());
        assert!((s - t).abs() <= 0.5 + 1e-6, "estimated {hms}, measured {t} s");
    }
    crate::common::assert_replays(&during, &tmp.path().join("during.replay"));
    // A rig session recorded before `[pipeline] rigs` existed was measured in turn, and replays so.
    let manifest = in_turn.join("manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    assert!(text.contains("rigs = false\n"));
    std::fs::write(&manifest, text.replace("rigs = false\n", "")).unwrap();
    crate::common::assert_replays(&in_turn, &tmp.path().join("in-turn.replay"));
}

#[test]
fn devices_that_reset_mid_sweep_are_stopped_re_homed_and_the_sweep_completes_and_replays() {
    // About one command in 330 reboots its device (a power glitch): the stages
    // lose their reference mid-move, the turntable mid-homing.
    let tmp = tempfile::tempdir().unwrap();
    let faults = tmp.path().join("resets.toml");
    std::fs::write(&faults, "[faults]\nreset = 0.003\n").unwrap();
    let in_turn = tmp.path().join("in-turn.toml");
    std::fs::write(&in_turn, "[pipeline]\nrigs = false\n").unwrap();
    for plan in [None, Some(&in_turn)] {
        let s = tmp.path().join(if plan.is_some() { "in-turn" } else { "during" });
        let mut args = vec!["--seed", "1", "--sim-config", faults.to_str().unwrap()];
        if let Some(p) = plan {
            args.extend(["--config", p.to_str().unwrap()]);
        }
        sweep("lab-goniometer.toml", &s, &args);
        assert_eq!(rows(&s).len(), 792);
        let log = std::fs::read_to_string(s.join("gonio.log")).unwrap();
        assert!(log.matches("re-homing").count() >= 10, "{log}");
        crate::common::assert_replays(&s, &s.with_extension("replay"));
    }
}

#[test]
fn an_adaptive_sweep_on_a_rig_keeps_its_time_budget_in_the_rig_s_own_seconds() {
    // The plan's [timing] is a GSP instrument's, whose scans take a quarter of a
    // second; a PR-655's take seconds. By it this budget ran to 1913 s.
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("adaptive.toml");
    std::fs::write(
        &plan,
        "[adaptive]\nenabled = true\nmodels = [\"lambert\"]\nmax_time_s = 600.0\n",
    )
    .unwrap();
    let s = tmp.path().join("s");
    sweep(
        "lab-goniometer.toml",
        &s,
        &["--seed", "1", "--config", plan.to_str().unwrap()],
    );
    let manifest = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
    let scale: f64 = manifest
        .lines()
        .find_map(|l| l.strip_prefix("time_scale = "))
        .unwrap_or_else(|| panic!("{manifest}"))
        .parse()
        .unwrap();
    assert!(scale > 5.0, "{scale}");
    let t = instrument_s(&s);
    assert!((500.0..660.0).contains(&t), "{t} s of a 600 s budget");
    crate::common::assert_replays(&s, &tmp.path().join("replay"));
}
