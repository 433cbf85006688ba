//! `gonio fit` as a user runs it: a session or a foreign CSV in, a ranking and `fit/` out; bad input refused.

use std::process::Command;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn golden() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean")
}

/// `gonio fit` of the clean golden session with `args`, results into `out`.
fn fit_clean(args: &[&str], out: &std::path::Path) -> std::process::Output {
    let out = gonio()
        .arg("fit")
        .arg(golden())
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    out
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
fn an_interleaved_csv_is_fitted_per_orientation_and_a_full_search_finds_the_same_fit() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("mixed.csv");
    // Orientations interleaved row by row; diffusers of albedo 0.3, 0.45 and 0.6.
    let mut text = String::from("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y,orientation_deg\n");
    for k in 0..400 {
        let (ti, to) = (5 + k % 70, (k * 7) % 75);
        for (o, y) in [(0, 30), (45, 45), (90, 60)] {
            text.push_str(&format!("{ti},{},{to},{},{y},{o}\n", k % 360, (k * 13) % 360));
        }
    }
    std::fs::write(&csv, text).unwrap();
    let fit = |extra: &[&str]| {
        let out = gonio()
            .arg("fit")
            .arg(&csv)
            .args(["--models", "lambert", "--restarts", "1"])
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let quick = fit(&[]);
    for (group, rho) in [("ψ 0°", "0.3000"), ("ψ 45°", "0.4500"), ("ψ 90°", "0.6000")] {
        let block = quick.split(group).nth(1).unwrap();
        assert!(block.contains(&format!("rho_d={rho}")), "{group}: {quick}");
    }
    let full = fit(&["--full-search"]);
    let ranking = |t: &str| {
        t.lines()
            .filter(|l| l.contains("rho_d="))
            .map(String::from)
            .collect::<Vec<_>>()
    };
    assert_eq!(ranking(&full), ranking(&quick));
    let pred = std::fs::read_to_string(tmp.path().join("mixed.fit/predictions.csv")).unwrap();
    // Grouped by orientation, each in the file's order.
    let orientations: Vec<&str> = pred.lines().skip(1).map(|l| l.split(',').nth(4).unwrap()).collect();
    assert_eq!(orientations.len(), 1200);
    assert!(orientations[..400].iter().all(|o| *o == "0.0") && orientations[800..].iter().all(|o| *o == "90.0"));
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
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("ψ 90° measured, fitted on 18 points: silk-ward"),
        "{text}"
    );
    assert!(text.contains("2 orientations fitted while the sweep ran"), "{text}");
}

/// The default plan's geometry (θ ≤ 80°) with silk-ward values at `truth`, times (1 + noise·z).
fn default_plan_silk_ward(truth: &[f64], noise: f64, seed: u64) -> Vec<gonio::fit::Sample> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let m = gonio::brdf::models::model("silk-ward").unwrap();
    let plan = gonio::sweep::plan::SweepConfig::default().plan().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    plan.steps
        .iter()
        .map(|s| s.point)
        .filter(|p| p.inc <= 80.0 && p.rcv.abs() <= 80.0)
        .map(|p| {
            let (l, v) = gonio::units::sample_directions(p.inc, p.rcv, 0.0, p.orientation);
            let z: f64 = StandardNormal.sample(&mut rng);
            gonio::fit::Sample {
                l,
                v,
                y: m.eval(truth, l, v) * (1.0 + noise * z),
                orientation: p.orientation,
                xyz: None,
                weight: 1.0,
            }
        })
        .collect()
}

const SILK: [f64; 8] = [0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0];

/// The default plan's geometry with the simulator's default fabric (the Sadeghi
/// crêpe de chine), noise-free: data no fitted model contains.
fn default_plan_fabric() -> Vec<gonio::fit::Sample> {
    let fabric = gonio::brdf::cloth::Fabric::preset("silk-crepe-de-chine").unwrap();
    let mut data = default_plan_silk_ward(&SILK, 0.0, 0);
    for s in &mut data {
        s.y = fabric.eval(s.l, s.v);
    }
    data
}

#[test]
fn the_final_polish_converges_where_the_model_does_not_fit_the_fabric() {
    // silk-ward on the simulator's default fabric (the Sadeghi crêpe de chine) at the
    // default plan's geometry: no silk-ward parameters fit it, the residuals stay
    // large, and a Gauss–Newton polish crawled along its valleys to the end of its
    // budget (330 steps). With the secant term it stops by its tolerance (4–88
    // steps on seeds 1–8).
    let data = default_plan_fabric();
    for seed in 1..=4 {
        let f = joint_silk_ward(&data, seed);
        assert!(f.polish.len() < 150, "seed {seed}: {} steps", f.polish.len());
    }
}

#[test]
fn a_model_that_holds_lambert_fits_the_fabric_at_least_as_well_as_lambert() {
    // Each of these reduces to Lambert (ks, ρs, σ or C at 0), so its fit can be no
    // worse than Lambert's. A polish that took a step the bounds had turned uphill
    // for converged once stopped blinn-phong 0.9 % above Lambert at ψ 0°.
    let data = gonio::fit::Dataset {
        samples: default_plan_fabric(),
        ..Default::default()
    };
    let nested = "phong,blinn-phong,ward-iso,ward-duer,ward-gmd,cook-torrance,oren-nayar,sheen";
    for seed in 1..=2 {
        let fits = gonio::fit::run::fit_all(
            &data,
            &format!("lambert,{nested}"),
            gonio::fit::run::Mode::PerOrientation,
            seed,
        )
        .unwrap();
        for f in &fits {
            let lambert = fits
                .iter()
                .find(|l| l.fit.model == "lambert" && l.orientation == f.orientation)
                .unwrap();
            assert!(
                f.fit.metrics.log <= lambert.fit.metrics.log * (1.0 + 1e-6),
                "seed {seed}, ψ {:?}: {} {:e} against lambert {:e}",
                f.orientation,
                f.fit.model,
                f.fit.metrics.log,
                lambert.fit.metrics.log
            );
        }
    }
}

/// The default joint silk-ward fit of `data` with `seed`.
fn joint_silk_ward(data: &[gonio::fit::Sample], seed: u64) -> gonio::fit::Fit {
    use gonio::fit::{FitConfig, Spec, Tie, fit};
    let m = gonio::brdf::models::model("silk-ward").unwrap();
    let ties = vec![Tie::Free; 8];
    fit(
        Spec { model: m, ties: &ties },
        data,
        &FitConfig::default(),
        seed,
        &mut |_| {},
    )
}

#[test]
fn the_default_joint_fit_recovers_noise_free_silk_ward_on_ten_of_ten_seeds() {
    let data = default_plan_silk_ward(&SILK, 0.0, 0);
    assert!(data.len() > 1000, "{}", data.len());
    let m = gonio::brdf::models::model("silk-ward").unwrap();
    for seed in 1..=10 {
        let f = joint_silk_ward(&data, seed);
        for (i, (got, want)) in f.params.iter().zip(SILK).enumerate() {
            assert!(
                ((got - want) / want).abs() < 1e-3,
                "seed {seed}: {} = {got}, want {want}",
                m.params()[i].name
            );
        }
    }
}

#[test]
fn with_one_percent_noise_silk_ward_lies_within_its_bootstrap_uncertainty() {
    use gonio::fit::{FitConfig, Spec, Tie, fit};
    let data = default_plan_silk_ward(&SILK, 0.01, 4);
    let m = gonio::brdf::models::model("silk-ward").unwrap();
    let ties = vec![Tie::Free; 8];
    let cfg = FitConfig {
        bootstrap: 30,
        ..FitConfig::default()
    };
    let f = fit(Spec { model: m, ties: &ties }, &data, &cfg, 1, &mut |_| {});
    for (i, want) in SILK.iter().enumerate() {
        let (got, sd) = (f.params[i], f.bootstrap_sd[i]);
        assert!(
            sd > 0.0 && (got - want).abs() <= 3.0 * sd,
            "{}: {got} ± {sd}, truth {want}",
            m.params()[i].name
        );
    }
}

#[test]
fn an_xyz_fit_shares_the_lobe_and_reports_albedos_and_colour_difference_per_channel() {
    let tmp = tempfile::tempdir().unwrap();
    let out = fit_clean(
        &["--models", "silk-ward,lambert", "--mode", "joint", "--channel", "XYZ"],
        tmp.path(),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("channels rho_d X/Y/Z="), "{text}");
    let summary: toml::Table = std::fs::read_to_string(tmp.path().join("summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let fits = summary["fits"].as_array().unwrap();
    let silk = fits.iter().find(|f| f["model"].as_str() == Some("silk-ward")).unwrap();
    let (x, y, z) = (&silk["params_x"], &silk["params"], &silk["params_z"]);
    // The shape is shared; the albedos differ by channel (the silk is yellowish: Z lowest).
    assert_eq!(x["alpha_x"].as_float(), y["alpha_x"].as_float());
    assert_eq!(z["w_r"].as_float(), y["w_r"].as_float());
    let rho = |t: &toml::Value| t["rho_d"].as_float().unwrap();
    assert!(rho(z) < rho(y) && rho(y) < 1.0, "{silk:?}");
    // The shaped model predicts the woven fabric's colour better than a grey Lambertian.
    let de = |name: &str| {
        let f = fits.iter().find(|f| f["model"].as_str() == Some(name)).unwrap();
        f["de00_mean"].as_float().unwrap()
    };
    assert!(de("lambert") > de("silk-ward") && de("silk-ward") > 0.0, "{fits:?}");
    let ranking = std::fs::read_to_string(tmp.path().join("ranking.csv")).unwrap();
    assert!(ranking.starts_with("group,rank,model,log,rms_cos,rms_cbrt,max_err,de00_mean,de00_max,"));
}

#[test]
fn an_xyz_fit_of_a_file_without_x_and_z_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("y-only.csv");
    std::fs::write(&csv, "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,Y\n30,0,10,180,60\n").unwrap();
    let out = gonio()
        .arg("fit")
        .arg(&csv)
        .args(["--models", "lambert", "--channel", "XYZ"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("an XYZ fit needs X, Y and Z columns"), "{err}");
}

#[test]
fn a_time_limit_ends_each_ga_and_the_summary_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--models",
        "ward-iso",
        "--mode",
        "joint",
        "--generations",
        "100000",
        "--time-limit",
        "0.000001",
    ];
    fit_clean(&args, tmp.path());
    let summary = std::fs::read_to_string(tmp.path().join("summary.toml")).unwrap();
    assert!(
        summary.contains("stops = [\"time\", \"time\", \"time\", \"time\"]"),
        "{summary}"
    );
}

/// A parameter the data push against a bound of its range is flagged, on the
/// command line and in `summary.toml`; one well inside is not.
#[test]
fn parameters_at_a_bound_are_flagged_in_the_output_and_the_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let out = fit_clean(&["--models", "cook-torrance,lambert", "--mode", "joint"], tmp.path());
    let text = String::from_utf8(out.stdout).unwrap();
    let summary: toml::Table = std::fs::read_to_string(tmp.path().join("summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let fits = summary["fits"].as_array().unwrap();
    for f in fits {
        let pinned: Vec<&str> = f["pinned"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let params = f["params"].as_table().unwrap();
        let model = gonio::brdf::models::model(f["model"].as_str().unwrap()).unwrap();
        for p in model.params() {
            let v = params[p.name].as_float().unwrap();
            let at = (v - p.lo).abs() <= 1e-4 * (p.hi - p.lo) || (v - p.hi).abs() <= 1e-4 * (p.hi - p.lo);
            assert_eq!(pinned.contains(&p.name), at, "{}: {} = {v}", f["model"], p.name);
            if at {
                assert!(
                    text.contains(&format!("{}={v:.4}", p.name)) && text.contains("! marks"),
                    "{text}"
                );
            }
        }
    }
    // The Fresnel term's F0 ends at its upper bound on this silk (0.2, docs/models.md §2).
    let ct = fits
        .iter()
        .find(|f| f["model"].as_str() == Some("cook-torrance"))
        .unwrap();
    assert!(
        ct["pinned"]
            .as_array()
            .unwrap()
            .iter()
            .any(|v| v.as_str() == Some("f0")),
        "{ct:?}"
    );
}

/// `gonio fit A B …` and `gonio fit DIR`: each session fitted into its own `fit/`,
/// all ranked together, the combined `ranking.csv` in `--out`; an input that
/// cannot be fitted is named and the others' results are kept.
#[test]
fn several_sessions_are_fitted_side_by_side_and_ranked_together() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("sessions");
    std::fs::create_dir_all(&root).unwrap();
    for name in ["a", "b"] {
        let s = crate::report::clean(&root.join(name));
        std::fs::rename(&s, root.join(name).join("s")).unwrap();
    }
    // sessions/a/s and sessions/b/s; `sessions/a` holds a session, so it stands for it.
    let combined = tmp.path().join("combined");
    let out = gonio()
        .args(["fit", "--models", "lambert,ward-iso", "--mode", "joint", "--out"])
        .arg(&combined)
        .arg(root.join("a"))
        .arg(root.join("b/s"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("combined ranking of 2 inputs"), "{text}");
    assert!(text.contains("per model, over every input and group"), "{text}");
    for name in ["a", "b"] {
        assert!(root.join(name).join("s/fit/summary.toml").exists(), "{name}");
    }
    let csv = std::fs::read_to_string(combined.join("ranking.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("input,group,rank,model,log"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 4, "{csv}");
    for name in ["sessions/a/s\",", "sessions/b/s\","] {
        assert_eq!(rows.iter().filter(|r| r.contains(name)).count(), 2, "{csv}");
    }
    // The same fit as alone: a's joint lambert row matches its own ranking.csv.
    let own = std::fs::read_to_string(root.join("a/s/fit/ranking.csv")).unwrap();
    let lambert = own.lines().find(|l| l.contains(",lambert,")).unwrap();
    assert!(rows.iter().any(|r| r.ends_with(lambert)), "{lambert} not in {csv}");

    // One input missing: the other is still fitted, and the missing one is named.
    std::fs::remove_dir_all(root.join("b/s/fit")).unwrap();
    let missing = tmp.path().join("nowhere.csv");
    let out = gonio()
        .args(["fit", "--models", "lambert", "--mode", "joint"])
        .arg(&missing)
        .arg(root.join("b/s"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("nowhere.csv") && text.contains("not fitted"), "{text}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 of 2 inputs"));
    assert!(root.join("b/s/fit/summary.toml").exists());
}

/// `fit_all_observed` tells its observer before each fit, in order, and once at the end.
#[test]
fn a_set_of_fits_reports_its_progress_fit_by_fit() {
    use gonio::fit::run::{Mode, fit_all_observed};
    let data = gonio::dataset::read(&golden(), 80.0).unwrap().data;
    let mut seen = Vec::new();
    let fits = fit_all_observed(
        &data,
        "lambert,ward-iso",
        Mode::Both,
        1,
        &gonio::fit::FitConfig::default(),
        &mut |p| seen.push((p.done, p.total, p.running.map(|(m, o)| (m.to_string(), o)))),
    )
    .unwrap();
    // Two orientations and the joint group, two models each.
    assert_eq!(fits.len(), 6);
    assert_eq!(seen.len(), 7, "{seen:?}");
    for (k, (done, total, running)) in seen.iter().enumerate() {
        assert_eq!((*done, *total), (k, 6), "{seen:?}");
        assert_eq!(running.is_none(), k == 6, "{seen:?}");
    }
    assert_eq!(seen[0].2, Some(("lambert".to_string(), Some(0.0))));
    assert_eq!(seen[5].2, Some(("ward-iso".to_string(), None)));
}

/// The fitted parameters and their uncertainties in `summary.toml` of `dir`.
fn fitted(dir: &std::path::Path) -> (toml::Table, toml::Table, toml::Table) {
    let text = std::fs::read_to_string(dir.join("summary.toml")).unwrap();
    let summary: toml::Table = toml::from_str(&text).unwrap();
    let fit = summary["fits"].as_array().unwrap()[0].as_table().unwrap().clone();
    let input = summary["input"].as_table().unwrap().clone();
    (
        fit["params"].as_table().unwrap().clone(),
        fit["u"].as_table().unwrap().clone(),
        input,
    )
}

#[test]
fn an_adaptive_sessions_rows_are_weighted_by_their_grid_shares_so_its_fit_lands_near_the_full_grids() {
    // No model fits the fabric, so where a third of the time puts its rows
    // decides the fit: weighted by the share of the grid each row stands for,
    // the fit lands within its uncertainty of the full grid's, and fitted
    // alike it does not.
    let base = tempfile::tempdir().unwrap();
    let plan = base.path().join("third.toml");
    std::fs::write(&plan, "[adaptive]\nenabled = true\nmax_time_s = 343\n").unwrap();
    let (full, third) = (base.path().join("full"), base.path().join("third"));
    for (dir, extra) in [(&full, None), (&third, Some(&plan))] {
        let mut cmd = gonio();
        cmd.args(["sweep", "--seed", "1", "--out"]).arg(dir);
        if let Some(plan) = extra {
            cmd.arg("--config").arg(plan);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let manifest = std::fs::read_to_string(third.join("manifest.toml")).unwrap();
    assert!(manifest.contains("the time budget is spent"), "{manifest}");
    let fit = |dir: &std::path::Path, out: &str, extra: &[&str]| {
        let out_dir = base.path().join(out);
        let run = gonio()
            .arg("fit")
            .arg(dir)
            .args(["--models", "microcylinder", "--mode", "joint", "--out"])
            .arg(&out_dir)
            .args(extra)
            .output()
            .unwrap();
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        (String::from_utf8(run.stdout).unwrap(), fitted(&out_dir))
    };
    let (full_text, (truth, _, full_input)) = fit(&full, "full-fit", &[]);
    assert!(
        !full_text.contains("weights:") && !full_input.contains_key("weights"),
        "{full_text}"
    );
    let (text, (weighted, u, input)) = fit(&third, "weighted", &[]);
    assert!(
        text.contains("weights: each row by its share of the adaptive sweep's grid of 1146 points"),
        "{text}"
    );
    assert!(input["weights"].as_str().unwrap().contains("(mean 1)"), "{input:?}");
    let (text, (alike, u_alike, input)) = fit(&third, "alike", &["--equal-weights"]);
    assert!(!text.contains("weights:") && !input.contains_key("weights"), "{text}");
    let worst = |p: &toml::Table, u: &toml::Table| {
        p.iter()
            .map(|(k, v)| (v.as_float().unwrap() - truth[k].as_float().unwrap()).abs() / u[k].as_float().unwrap())
            .fold(0.0, f64::max)
    };
    let (w, a) = (worst(&weighted, &u), worst(&alike, &u_alike));
    assert!(
        w < 1.0 && a > 1.0 && w < a,
        "weighted {w:.2} u, alike {a:.2} u from the full grid's fit"
    );
}
