//! No nonsense accepted: every numeric input of the config files, the CSVs and the
//! options is checked against its domain and refused, exit 2, naming the input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn run(args: &[&str]) -> Output {
    gonio().args(args).stdin(Stdio::null()).output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Asserts `out` is a usage error (exit 2) whose message contains every one of `parts`.
fn refused(out: &Output, parts: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for p in parts {
        assert!(err.contains(p), "{p:?} not in: {err}");
    }
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `gonio fit CSV` of the Lambertian model alone, one restart, with `args`.
fn fit_lambert(csv: &Path, args: &[&str]) -> Output {
    gonio()
        .arg("fit")
        .arg(csv)
        .args(["--models", "lambert", "--restarts", "1"])
        .args(args)
        .output()
        .unwrap()
}

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean")
}

const GEOMETRY_HEADER: &str = "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,orientation_deg,brdf_Y_sr\n";

/// A CSV of a perfect diffuser of albedo 0.8 (f_r = 0.8/π), θo 0–70°, with `extra` rows after.
fn diffuser_csv(extra: &str) -> String {
    let mut text = String::from(GEOMETRY_HEADER);
    for to in (0..=70).step_by(10) {
        text.push_str(&format!("30,0,{to},180,0,{}\n", 0.8 / std::f64::consts::PI));
    }
    text.push_str(extra);
    text
}

#[test]
fn a_plan_value_out_of_its_domain_is_refused_naming_file_line_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (
            "[timing]\nreadout_ms = 10.0\narm_speed_dps = 0.0\n",
            3,
            "timing.arm_speed_dps",
        ),
        ("[timing]\narm_speed_dps = nan\n", 2, "timing.arm_speed_dps"),
        (
            "[geometry]\nocclusion_margin_deg = -1.0\n",
            2,
            "geometry.occlusion_margin_deg",
        ),
        (
            "[geometry]\norientation_deg = [0.0, 360.0, 90.0]\n",
            2,
            "geometry.orientation_deg",
        ),
        ("[geometry]\nview_deg = [-20.0, 10.0, 10.0]\n", 2, "geometry.view_deg"),
        (
            "[geometry]\nincidence_deg = [15.0, 1e300]\n",
            2,
            "geometry.incidence_deg",
        ),
        ("[references]\nwarmup_max_s = -inf\n", 2, "references.warmup_max_s"),
    ];
    for (text, line, key) in cases {
        let p = write(tmp.path(), "plan.toml", text);
        let out = gonio().arg("plan").arg("--config").arg(&p).output().unwrap();
        refused(&out, &[&format!("{}:{line}:", p.display()), &format!("key `{key}`")]);
    }
}

#[test]
fn a_plan_of_more_than_100000_points_is_refused_before_it_is_listed() {
    let tmp = tempfile::tempdir().unwrap();
    let p = write(
        tmp.path(),
        "plan.toml",
        "[geometry]\nview_deg = { start = -80.0, stop = 80.0, step = 1e-7 }\n",
    );
    let out = gonio().arg("plan").arg("--config").arg(&p).output().unwrap();
    refused(
        &out,
        &[
            &format!("{}:2:", p.display()),
            "key `geometry.view_deg`",
            "a plan holds at most 100000",
        ],
    );
}

#[test]
fn simulator_fault_rates_outside_0_1_are_refused_before_serving() {
    let tmp = tempfile::tempdir().unwrap();
    for (text, key) in [
        ("[faults]\ngarble = 1.5\n", "faults.garble"),
        ("[faults]\nlamp = -0.2\n", "faults.lamp"),
        ("[motion]\narm_speed_dps = nan\n", "motion.arm_speed_dps"),
        ("[sample]\nalpha_x = 0.0\nmodel = \"silk-ward\"\n", "sample.alpha_x"),
        // A silk-ward parameter given to the default fabric would be silently ignored.
        ("[sample]\nk = 0.9\n", "sample.k"),
        ("[sample]\nmodel = \"velvet\"\n", "sample.model"),
        ("[detector]\naperture_deg = 9.0\n", "detector.aperture_deg"),
        ("[lamp]\ndivergence_deg = -1.0\n", "lamp.divergence_deg"),
    ] {
        let p = write(tmp.path(), "sim.toml", text);
        let out = gonio()
            .args(["sim", "--stdio", "--config"])
            .arg(&p)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        refused(&out, &[&format!("{}:2:", p.display()), &format!("key `{key}`")]);
    }
}

#[test]
fn nan_infinite_and_huge_angles_in_a_csv_are_refused_naming_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    for (row, column) in [
        ("NaN,0,10,180,0,0.25\n", "theta_i_deg"),
        ("30,inf,10,180,0,0.25\n", "phi_i_deg"),
        ("30,0,1e300,180,0,0.25\n", "theta_o_deg"),
        ("30,0,10,-inf,0,0.25\n", "phi_o_deg"),
        ("30,0,10,180,nan,0.25\n", "orientation_deg"),
        ("30,0,10,180,0,inf\n", "brdf_Y_sr"),
    ] {
        let csv = write(tmp.path(), "bad.csv", &diffuser_csv(row));
        let out = fit_lambert(&csv, &[]);
        refused(&out, &["bad.csv:10:", &format!("{column} is ")]);
    }
}

#[test]
fn a_csv_with_a_byte_order_mark_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = write(tmp.path(), "bom.csv", &format!("\u{feff}{}", diffuser_csv("")));
    let out = fit_lambert(&csv, &["--mode", "joint"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("rho_d=0.8000"));
}

#[test]
fn max_theta_keeps_points_read_back_a_few_millidegrees_beyond_it() {
    let tmp = tempfile::tempdir().unwrap();
    // Nominal 80°, read back 80.004°: kept; 80.5° is beyond.
    let csv = write(
        tmp.path(),
        "edge.csv",
        &diffuser_csv("30,0,80.004,180,0,0.2546\n30,0,80.5,180,0,0.2546\n"),
    );
    let out = fit_lambert(&csv, &["--mode", "joint"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("fitted 9 samples (0 left out as invalid, 1 beyond 80°)"),
        "{text}"
    );
}

#[test]
fn eval_refuses_parameters_outside_the_model_bounds_and_repeated_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let g = write(
        tmp.path(),
        "g.csv",
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg\n30,0,30,180\n",
    );
    let g = g.to_str().unwrap();
    for (params, parts) in [
        ("rho_d=0.5,rho_s=0.1,alpha=0", &["alpha = 0", "[0.005, 0.6]"][..]),
        ("rho_d=-1,rho_s=0.1,alpha=0.2", &["rho_d = -1", "[0, 1]"]),
        ("rho_d=5,rho_s=0.1,alpha=0.2", &["rho_d = 5"]),
        ("rho_d=NaN,rho_s=0.1,alpha=0.2", &["rho_d = NaN"]),
        ("rho_d=0.5,rho_s=0.1,alpha=0.2,rho_d=0.6", &["rho_d is given twice"]),
    ] {
        let out = run(&["eval", "--model", "ward-iso", "--params", params, "--geometry", g]);
        refused(&out, parts);
    }
    let bad = write(
        tmp.path(),
        "bad.csv",
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg\n30,0,30,180\nnan,0,30,180\n",
    );
    let out = run(&[
        "eval",
        "--model",
        "lambert",
        "--params",
        "rho_d=0.5",
        "--geometry",
        bad.to_str().unwrap(),
    ]);
    refused(&out, &["bad.csv:3: theta_i_deg is nan"]);
}

#[test]
fn ga_options_outside_their_domain_are_refused_naming_the_flag() {
    let session = golden();
    let session = session.to_str().unwrap();
    // Never into the golden session, should an option be taken.
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().to_str().unwrap();
    for (flag, value) in [
        ("--population", "0"),
        ("--generations", "0"),
        ("--restarts", "0"),
        ("--bootstrap", "-1"),
        ("--selection", "tournament:0"),
        ("--selection", "rank:3"),
        ("--time-limit", "nan"),
        ("--time-limit", "-1"),
        ("--max-theta", "nan"),
        ("--max-theta", "1e300"),
    ] {
        // `--flag=value`, so that clap takes a value starting with `-` as the value.
        let out = run(&["fit", session, "--out", out_dir, &format!("{flag}={value}")]);
        refused(&out, &[flag, value]);
    }
}

#[test]
fn fit_out_is_checked_before_the_fit() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "taken", "a file, not a directory");
    // Nothing to fit either: the output is what is refused, so it was checked first.
    let csv = write(
        tmp.path(),
        "grazing.csv",
        &format!("{GEOMETRY_HEADER}85,0,10,180,0,0.2\n"),
    );
    let out = gonio()
        .arg("fit")
        .arg(&csv)
        .arg("--out")
        .arg(file.join("fit"))
        .output()
        .unwrap();
    refused(&out, &["--out"]);
}

#[test]
fn demo_refuses_unknown_models_before_the_sweep() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("demo");
    let out = gonio()
        .args(["demo", "--models", "bogus", "--out"])
        .arg(&session)
        .output()
        .unwrap();
    refused(&out, &["unknown model \"bogus\""]);
    assert!(!session.exists(), "the sweep ran before the models were checked");
}

#[test]
fn exporting_parameters_of_a_session_without_fits_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    for format in ["json", "toml"] {
        let out = gonio()
            .arg("export")
            .arg(golden())
            .args(["--format", format, "--out"])
            .arg(tmp.path())
            .output()
            .unwrap();
        refused(&out, &["no fits", "gonio fit"]);
    }
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
}

/// The fuzz of every numeric input: NaN, ±∞, huge, negative and zero values (and
/// arbitrary ones) into each config key, CSV column, `eval` parameter and option;
/// each is refused naming the input, or accepted with a finite result.
mod fuzz {
    use std::path::Path;

    use clap::Parser as _;
    use gonio::cli::Cli;
    use gonio::sim::SimConfig;
    use gonio::sweep::plan::{MAX_PLAN_POINTS, PlanError, SweepConfig};
    use proptest::prelude::*;

    /// Values every numeric input must refuse, and some it may take.
    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(1e300),
            Just(-1e300),
            Just(-1.0),
            Just(0.0),
            -1e4..1e4f64,
            any::<f64>(),
        ]
    }

    fn must_refuse(v: f64) -> bool {
        !v.is_finite() || v.abs() >= 1e300
    }

    /// Every numeric leaf of a TOML table: its path (array indices included) and the key naming it.
    fn leaves(v: &toml::Value, path: Vec<String>, key: &str, out: &mut Vec<(Vec<String>, String)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if key.is_empty() {
                        k.clone()
                    } else {
                        format!("{key}.{k}")
                    };
                    let mut p = path.clone();
                    p.push(k.clone());
                    leaves(v, p, &key, out);
                }
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    let mut p = path.clone();
                    p.push(i.to_string());
                    leaves(v, p, key, out);
                }
            }
            toml::Value::Float(_) | toml::Value::Integer(_) => out.push((path, key.to_string())),
            _ => {}
        }
    }

    fn set(v: &mut toml::Value, path: &[String], x: f64) {
        match (v, path.split_first()) {
            (v, None) => *v = toml::Value::Float(x),
            (toml::Value::Table(t), Some((k, rest))) => set(t.get_mut(k).unwrap(), rest, x),
            (toml::Value::Array(a), Some((i, rest))) => set(&mut a[i.parse::<usize>().unwrap()], rest, x),
            _ => unreachable!(),
        }
    }

    fn shipped(name: &str) -> (toml::Value, Vec<(Vec<String>, String)>) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(name);
        let v = toml::Value::Table(toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap());
        let mut out = Vec::new();
        leaves(&v, vec![], "", &mut out);
        (v, out)
    }

    /// The shipped file with one leaf set to `x`, parsed; an error must start with the
    /// file and the line of the key, and name the key (its last part for a type error).
    fn check_config<T, F>(name: &str, leaf: usize, x: f64, accepted: F) -> Result<(), TestCaseError>
    where
        T: serde::de::DeserializeOwned + gonio::domain::Validate,
        F: FnOnce(T) -> Result<(), TestCaseError>,
    {
        let (mut v, leaves) = shipped(name);
        let (path, key) = &leaves[leaf % leaves.len()];
        set(&mut v, path, x);
        let text = toml::to_string(&v).unwrap();
        match gonio::config::parse::<T>(Path::new(name), &text) {
            Ok(cfg) => {
                prop_assert!(!must_refuse(x), "{key} = {x} accepted");
                accepted(cfg)
            }
            Err(e) => {
                let e = e.to_string();
                // A plan too large to list is named by the angle set whose size it is
                // (a range's tiny `step`, say), not by the number inside it.
                let named = match key.rsplit_once('.') {
                    Some((set, _)) if e.contains("points") && e.contains(&format!("key `{set}`")) => set,
                    _ => key.as_str(),
                };
                let last = named.rsplit('.').next().unwrap();
                prop_assert!(
                    e.contains(&format!("key `{named}`")) || e.contains(&format!("key `{last}`")),
                    "{e}"
                );
                let line = e.split(':').nth(1).unwrap().parse::<usize>().unwrap();
                let at = text.lines().nth(line - 1).unwrap();
                prop_assert!(at.contains(last), "{e}: line {line} is {at:?}");
                Ok(())
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn every_sweep_plan_value_is_refused_naming_its_line_or_plans_finitely(leaf in 0usize..1000, x in value()) {
            check_config::<SweepConfig, _>("sweep.toml", leaf, x, |cfg| {
                match cfg.plan() {
                    Ok(p) => {
                        prop_assert!(p.total_s.is_finite() && p.motion_s.is_finite() && p.naive_motion_s.is_finite());
                        prop_assert!(p.steps.len() as f64 <= MAX_PLAN_POINTS);
                        Ok(())
                    }
                    Err(PlanError::AllOccluded(_)) => Ok(()),
                    Err(e) => Err(TestCaseError::fail(format!("validated, then refused: {e}"))),
                }
            })?;
        }

        #[test]
        fn every_simulator_value_is_refused_naming_its_line(leaf in 0usize..1000, x in value()) {
            check_config::<SimConfig, _>("sim.toml", leaf, x, |cfg| {
                // What was accepted gives finite physics: lamp, detector and both surfaces.
                use gonio::protocol::command::HolderSlot;
                let o = gonio::sim::optics::Optics::new(&cfg.lamp, &cfg.detector, &cfg.sample);
                for t in [0.0, 600.0, 7200.0] {
                    prop_assert!(o.lamp_level(t).is_finite() && o.temperature(t).is_finite());
                }
                for pose in [[0.0, 30.0, 0.0, 0.0], [60.0, -80.0, 0.0, 45.0], [45.0, 45.0, 0.0, 90.0]] {
                    for i in [0, 20, 40] {
                        for h in [HolderSlot::Sample, HolderSlot::White] {
                            prop_assert!(o.beta(h, i, pose).is_finite(), "{:?} at {:?}", h, pose);
                        }
                    }
                }
                let _ = gonio::sim::Simulator::new(cfg);
                Ok(())
            })?;
        }

        #[test]
        fn every_csv_cell_is_refused_naming_file_line_and_column_or_fits_finitely(col in 0usize..6, row in 0usize..8, x in value()) {
            let tmp = tempfile::tempdir().unwrap();
            let mut text = String::from(super::GEOMETRY_HEADER);
            let mut names = super::GEOMETRY_HEADER.trim().split(',');
            let name = names.nth(col).unwrap();
            for r in 0..8 {
                let mut cells = [30.0, 0.0, 10.0 * r as f64, 180.0, 0.0, 0.25];
                if r == row {
                    cells[col] = x;
                }
                let cells: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
                text.push_str(&cells.join(","));
                text.push('\n');
            }
            let p = tmp.path().join("cells.csv");
            std::fs::write(&p, &text).unwrap();
            match gonio::cli::fit::read_dataset(&p, 80.0) {
                Ok(d) => {
                    // NaN is allowed only as the sweep's marker of an unmeasured value.
                    prop_assert!(!must_refuse(x) || (col == 5 && x.is_nan()), "{name} = {x} accepted");
                    for s in &d.samples {
                        prop_assert!(s.y.is_finite() && s.orientation.is_finite());
                        prop_assert!([s.l.x, s.l.y, s.l.z, s.v.x, s.v.y, s.v.z].iter().all(|c| c.is_finite()));
                    }
                }
                Err(e) => {
                    let e = format!("{e:#}");
                    prop_assert!(e.contains(&format!("cells.csv:{}: {name} is ", row + 2)), "{e}");
                }
            }
        }

        #[test]
        fn every_fit_option_is_refused_naming_the_flag_or_in_its_domain(opt in 0usize..7, x in value(), n in -5i64..200_000) {
            let (flag, text) = match opt {
                0 => ("--population", n.to_string()),
                1 => ("--generations", n.to_string()),
                2 => ("--restarts", n.to_string()),
                3 => ("--bootstrap", n.to_string()),
                4 => ("--time-limit", x.to_string()),
                5 => ("--max-theta", x.to_string()),
                _ => ("--selection", format!("tournament:{}", n % 300)),
            };
            match Cli::try_parse_from(["gonio", "fit", "s", &format!("{flag}={text}")]) {
                Ok(Cli { command: gonio::cli::Command::Fit(a) }) => {
                    let ok = match opt {
                        0 => a.population.is_some_and(|p| (4..=100_000).contains(&p)),
                        1 => a.generations.is_some_and(|g| (1..=1_000_000).contains(&g)),
                        2 => a.restarts.is_some_and(|r| (1..=1000).contains(&r)),
                        3 => a.bootstrap <= 10_000,
                        4 => a.time_limit.is_some_and(|t| t.is_finite() && t > 0.0),
                        5 => a.max_theta.is_finite() && a.max_theta > 0.0 && a.max_theta <= 90.0,
                        _ => matches!(a.selection, gonio::fit::Selection::Tournament { k } if (1..=100).contains(&k)),
                    };
                    prop_assert!(ok, "{flag} {text} accepted");
                }
                Ok(_) => prop_assert!(false),
                Err(e) => {
                    let s = e.to_string();
                    prop_assert!(s.contains(flag), "{s}");
                    prop_assert_eq!(e.exit_code(), 2);
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn every_eval_parameter_is_refused_naming_it_or_gives_a_finite_value(k in 0usize..3, x in value()) {
            let tmp = tempfile::tempdir().unwrap();
            let g = tmp.path().join("g.csv");
            std::fs::write(&g, "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg\n30,0,30,180\n0,0,60,90\n").unwrap();
            let mut values = [0.5, 0.1, 0.2];
            values[k] = x;
            let names = ["rho_d", "rho_s", "alpha"];
            let params: Vec<String> = names.iter().zip(values).map(|(n, v)| format!("{n}={v}")).collect();
            let out = super::run(&["eval", "--model", "ward-iso", "--params", &params.join(","), "--geometry", g.to_str().unwrap()]);
            if out.status.success() {
                prop_assert!(!must_refuse(x));
                let text = String::from_utf8_lossy(&out.stdout);
                for line in text.lines().skip(1) {
                    let f: f64 = line.rsplit(',').next().unwrap().parse().unwrap();
                    prop_assert!(f.is_finite() && f >= 0.0, "{line}");
                }
            } else {
                prop_assert_eq!(out.status.code(), Some(2));
                let err = super::stderr(&out);
                let named = format!("{} = ", names[k]);
                prop_assert!(err.contains(&named), "{}", err);
            }
        }
    }
}
