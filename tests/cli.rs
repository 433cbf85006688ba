//! The `gonio` binary end to end: exit codes, and the simulator served to other processes.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};

use gonio::driver::Driver;
use gonio::protocol::transcript::Transcript;
use gonio::transport::serial;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

/// Starts `gonio args...` and returns it with the first line it printed.
fn spawn_first_line(args: &[&str]) -> (Child, String) {
    let mut child = gonio()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (child, line.trim().to_string())
}

#[test]
fn demo_sweeps_the_default_plan_into_a_session_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("demo");
    let out = gonio()
        .args(["demo", "--models", "lambert,silk-ward", "--out"])
        .arg(&session)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("measured 1146 points"), "{text}");
    let rows = std::fs::read_to_string(session.join("measurements.csv")).unwrap();
    assert_eq!(rows.lines().filter(|l| !l.starts_with('#')).count(), 1 + 1146);
    let manifest = std::fs::read_to_string(session.join("manifest.toml")).unwrap();
    assert!(
        manifest.contains("status = \"complete\"") && manifest.contains("GSP-SIM 1.0.0 SN0001"),
        "{manifest}"
    );
    assert!(text.contains("joint fit of"), "{text}");
    let ranking = std::fs::read_to_string(session.join("fit/ranking.csv")).unwrap();
    assert!(
        ranking.lines().nth(1).unwrap().starts_with("joint,1,silk-ward,"),
        "silk-ward ranks first: {ranking}"
    );
    let log = std::fs::read_to_string(session.join("gonio.log")).unwrap();
    assert!(
        log.contains("sweep starting") && log.contains("sweep finished"),
        "{log}"
    );
    let t = Transcript::parse(&std::fs::read_to_string(session.join("transcript.log")).unwrap()).unwrap();
    assert!(t.entries.len() > 10_000 && t.entries.iter().all(|e| e.wall.is_some()));
}

#[test]
fn sim_on_stdio_answers_typed_commands_and_reports_completion() {
    let mut child = gonio()
        .arg("sim")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"/01 0 get id\r/01 0 07 home\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert!(lines[0].starts_with("@01 0 OK IDLE WH GSP-SIM 1.0.0 SN0001:"), "{text}");
    assert!(lines[1].starts_with("@01 0 07 OK BUSY WH 0:"), "{text}");
    assert!(lines[2].starts_with("!01 0 IDLE -- 07:"), "{text}");
}

#[test]
fn sim_pty_prints_its_device_path_first_and_the_driver_can_use_it() {
    let (mut child, path) = spawn_first_line(&["sim", "--pty"]);
    assert!(path.starts_with("/dev/"), "{path}");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let id = rt.block_on(async {
        let mut d = Driver::new(serial::open(&path, 38_400).unwrap());
        d.home().await.unwrap();
        d.identify(2).await.unwrap()
    });
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(id.model, "GSP-SIM");
}

#[test]
fn sim_tcp_serves_identify() {
    let (mut child, addr) = spawn_first_line(&["sim", "--tcp", "127.0.0.1:0"]);
    let out = gonio().args(["identify", "--tcp", &addr]).output().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("goniometer    GSP-SIM 1.0.0 SN0001"), "{text}");
    assert!(text.contains("NOTREF"), "{text}");
}

#[test]
fn a_non_loopback_tcp_address_needs_allow_remote() {
    let out = gonio().args(["sim", "--tcp", "0.0.0.0:0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--allow-remote"));
}

#[test]
fn a_malformed_config_exits_2_naming_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sweep.toml");
    std::fs::write(&path, "[sample]\nname = \"x\"\n[geometry]\nviews = [1.0]\n").unwrap();
    let out = gonio().args(["plan", "--config"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("{}:4:", path.display())) && err.contains("key `views`"),
        "{err}"
    );
}

#[test]
fn a_missing_serial_port_exits_3_naming_it() {
    let out = gonio()
        .args(["identify", "--port", "/dev/gonio-absent"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/dev/gonio-absent"));
}

#[test]
fn eval_adds_f_r_to_a_geometry_file_and_names_missing_or_unknown_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("g.csv");
    std::fs::write(
        &g,
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,label\n60,0,60,180,G2\n",
    )
    .unwrap();
    let out = gonio()
        .args([
            "eval",
            "--model",
            "ward-iso",
            "--params",
            "rho_d=0,rho_s=1,alpha=0.1",
            "--geometry",
        ])
        .arg(&g)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let v: f64 = text
        .lines()
        .nth(1)
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((v - 15.91549431).abs() < 1e-7, "{text}");
    let out = gonio()
        .args(["eval", "--model", "ward-iso", "--params", "rho_d=0", "--geometry"])
        .arg(&g)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing: rho_s, alpha"));
    let out = gonio()
        .args(["eval", "--model", "wardd", "--geometry"])
        .arg(&g)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("the models are: lambert, phong"));
}
