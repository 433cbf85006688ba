//! Ctrl-C on a sweep measured in real time: it stops the lamp's warm-up wait at
//! once, a second Ctrl-C kills, and a stopped session replays.

use std::io::BufRead;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

/// A simulator in real time on TCP, with `settings` (TOML) and fast axes.
fn realtime_sim(dir: &Path, settings: &str) -> (Child, String) {
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, settings).unwrap();
    crate::common::sim_on_tcp(&["--realtime".as_ref(), "--config".as_ref(), cfg.as_os_str()])
}

/// A sweep of the small plan over TCP into `out`; its stderr lines arrive on the receiver.
fn sweep(addr: &str, out: &Path) -> (Child, Receiver<String>) {
    let plan = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/small-plan.toml");
    let mut child = gonio()
        .args(["sweep", "--tcp", addr, "--config"])
        .arg(plan)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

/// Waits (at most a minute) for a stderr line containing `text`.
fn wait_for(rx: &Receiver<String>, text: &str) {
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("no line with {text:?}"));
        if line.contains(text) {
            return;
        }
    }
}

fn sigint(child: &Child) {
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

const FAST_AXES: &str =
    "[motion]\narm_speed_dps = 1000.0\narm_accel_dps2 = 10000.0\nrot_speed_dps = 1000.0\nrot_accel_dps2 = 10000.0\n";

#[test]
fn ctrl_c_during_the_lamp_warm_up_stops_at_once_and_the_session_replays() {
    let tmp = tempfile::tempdir().unwrap();
    // An hour of warm-up: without a stop that honours Ctrl-C, the sweep would wait it out.
    let (mut sim, addr) = realtime_sim(tmp.path(), &format!("{FAST_AXES}[lamp]\nwarmup_s = 3600.0\n"));
    let s = tmp.path().join("s");
    let (mut child, rx) = sweep(&addr, &s);
    wait_for(&rx, "lamp warming up: 3600 s left");
    let asked = std::time::Instant::now();
    sigint(&child);
    let st = child.wait().unwrap();
    let took = asked.elapsed();
    let _ = sim.kill();
    let _ = sim.wait();
    assert_eq!(st.code(), Some(1));
    // The warm-up wait checks for a stop every 250 ms; a lamp poll is 5 s.
    assert!(took < Duration::from_secs(4), "{took:?}");
    let manifest = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
    assert!(manifest.contains("stopped on request"), "{manifest}");
    crate::common::assert_replays(&s, &tmp.path().join("r"));
}

#[test]
fn a_second_ctrl_c_kills_and_every_finished_row_stays_whole() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    // Slow arms keep the runner in its point, then in parking, well after the first Ctrl-C.
    let (mut sim, addr) = realtime_sim(
        tmp.path(),
        "[motion]\narm_speed_dps = 40.0\narm_accel_dps2 = 400.0\npower_on = [0.0, 0.0, 0.0, 0.0]\n[lamp]\nwarmup_s = 0.0\n",
    );
    let s = tmp.path().join("s");
    let (mut child, rx) = sweep(&addr, &s);
    wait_for(&rx, "points to measure");
    sigint(&child);
    wait_for(&rx, "Ctrl-C again to kill");
    sigint(&child);
    let st = child.wait().unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    assert_eq!(
        st.signal(),
        Some(2),
        "{st:?}: ended by SIGINT, not by finishing the stop"
    );
    let text = std::fs::read_to_string(s.join("measurements.csv")).unwrap();
    assert!(text.ends_with('\n'));
}
