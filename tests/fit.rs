//! `gonio fit` as a user runs it: a session or a foreign CSV in, a ranking and `fit/` out; bad input refused.

use std::process::Command;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn golden() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean")
}

#[test]
fn fitting_a_session_ranks_silk_ward_first_and_writes_every_result_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = gonio()
        .arg("fit")
        .arg(golden())
        .args(["--models", "lambert,ward-iso,silk-ward", "--restarts", "2", "--out"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    for g in ["ψ 0°", "ψ 90°", "joint"] {
        let block = text.split(g).nth(1).unwrap();
        let first = block.lines().nth(2).unwrap();
        assert!(first.contains("silk-ward"), "{g}: {first}");
    }
    for f in ["summary.toml", "ranking.csv", "predictions.csv", "convergence.csv"] {
        assert!(tmp.path().join(f).exists(), "{f}");
    }
    let summary: toml::Table = std::fs::read_to_string(tmp.path().join("summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(summary["fits"].as_array().unwrap().len(), 9);
    let pred = std::fs::read_to_string(tmp.path().join("predictions.csv")).unwrap();
    assert_eq!(pred.lines().count(), 1 + 36);
}

#[test]
fn a_foreign_csv_with_only_geometry_and_y_is_fitted() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("other.csv");
    let mut text = String::from("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y\n");
    for to in (0..=70).step_by(10) {
        // A perfect diffuser of albedo 0.6: Y = 60 everywhere.
        text.push_str(&format!("30,0,{to},180,60\n"));
    }
    // Beyond --max-theta (default 80°): left out, and counted, however wrong its value.
    text.push_str("30,0,85,180,5\n");
    std::fs::write(&csv, text).unwrap();
    let out = gonio()
        .arg("fit")
        .arg(&csv)
        .args(["--models", "lambert", "--mode", "joint", "--restarts", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("rho_d=0.6000"), "{text}");
    assert!(
        text.contains("fitted 8 samples (0 left out as invalid, 1 beyond 80°)"),
        "{text}"
    );
}

#[test]
fn bad_fit_input_is_refused_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("bad.csv");
    std::fs::write(
        &csv,
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr\n30,0,10,180,0.2\n30,0,x,180,0.2\n",
    )
    .unwrap();
    let out = gonio().arg("fit").arg(&csv).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("bad.csv:3: theta_o_deg is \"x\""),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    std::fs::write(
        &csv,
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr\n85,0,10,180,0.2\n30,0,10,180,nan\n",
    )
    .unwrap();
    let out = gonio().arg("fit").arg(&csv).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no usable samples"));

    let out = gonio()
        .arg("fit")
        .arg(golden())
        .args(["--models", "ward,phong"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown model \"ward\"; the models are: lambert"));
}

#[test]
fn sweep_fit_fits_right_after_acquisition() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/small-plan.toml");
    let s = tmp.path().join("s");
    let out = gonio()
        .args(["sweep", "--fit", "lambert,silk-ward", "--config"])
        .arg(&plan)
        .arg("--out")
        .arg(&s)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ranking = std::fs::read_to_string(s.join("fit/ranking.csv")).unwrap();
    assert!(
        ranking.lines().nth(1).unwrap().starts_with("joint,1,silk-ward,"),
        "{ranking}"
    );
}
