//! The cloth models against the independent implementation of `docs/cloth.md`
//! in `cloth_spec`, on random geometries, through the library and through `gonio eval`.

use gonio::brdf::cloth::{Fabric, Microcylinder, PRESETS, Sheen};
use gonio::brdf::models::Model;
use gonio::units::Vec3;
use rand::{Rng, SeedableRng};

use crate::cloth_spec;

fn v(d: [f64; 3]) -> Vec3 {
    Vec3::new(d[0], d[1], d[2])
}

/// 400 random (θi, φi, θo, φo) in degrees, over the model's valid range θ ≤ 85°.
fn geometries() -> Vec<[f64; 4]> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    (0..400)
        .map(|_| {
            [
                r.random_range(0.0..85.0),
                r.random_range(-180.0..180.0),
                r.random_range(0.0..85.0),
                r.random_range(-180.0..180.0),
            ]
        })
        .collect()
}

fn close(got: f64, want: f64, what: &str) {
    let tol = 1e-9 * want.abs().max(1e-12);
    assert!(
        (got - want).abs() <= tol,
        "{what}: {got:e} vs the specification's {want:e}"
    );
}

#[test]
fn the_cloth_models_agree_with_an_independent_implementation_on_random_geometries() {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for g in geometries() {
        let (a, b) = (cloth_spec::dir(g[0], g[1]), cloth_spec::dir(g[2], g[3]));
        let phi0: f64 = r.random_range(-90.0..90.0);
        for name in PRESETS {
            let mut f = Fabric::preset(name).unwrap();
            f.phi0_deg = phi0;
            close(
                f.eval(v(a), v(b)),
                cloth_spec::sadeghi(name, phi0, a, b),
                &format!("{name} {g:?}"),
            );
        }
        let p = [
            r.random_range(0.0..1.0),
            r.random_range(0.0..1.0),
            r.random_range(0.0..1.0),
            r.random_range(0.0..1.0),
            r.random_range(1.0..40.0),
            r.random_range(1.0..60.0),
            r.random_range(0.0..60.0),
            r.random_range(0.0..60.0),
            phi0,
        ];
        close(
            Microcylinder.eval(&p, v(a), v(b)),
            cloth_spec::microcylinder(&p, a, b),
            &format!("microcylinder {p:?} {g:?}"),
        );
        let s = [
            r.random_range(0.0..1.0),
            r.random_range(0.0..1.0),
            r.random_range(0.01f64..1.0),
        ];
        close(
            Sheen.eval(&s, v(a), v(b)),
            cloth_spec::sheen(s[0], s[1], s[2], a, b),
            &format!("sheen {s:?} {g:?}"),
        );
    }
}

#[test]
fn gonio_eval_evaluates_a_fabric_preset_and_refuses_an_unknown_one() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("g.csv");
    let gs = &geometries()[..20];
    let body: String = gs
        .iter()
        .map(|g| format!("{},{},{},{}\n", g[0], g[1], g[2], g[3]))
        .collect();
    std::fs::write(&csv, format!("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg\n{body}")).unwrap();
    let eval = |params: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
            .args(["eval", "--model", "sadeghi", "--params", params, "--geometry"])
            .arg(&csv)
            .output()
            .unwrap()
    };
    let out = eval("preset=silk-crepe-de-chine,phi0_deg=20");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    for (line, g) in text.lines().skip(1).zip(gs) {
        let got: f64 = line.rsplit(',').next().unwrap().parse().unwrap();
        let (a, b) = (cloth_spec::dir(g[0], g[1]), cloth_spec::dir(g[2], g[3]));
        close(
            got,
            cloth_spec::sadeghi("silk-crepe-de-chine", 20.0, a, b),
            &format!("{g:?}"),
        );
    }
    let bad = eval("preset=velvet,phi0_deg=0");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("silk-crepe-de-chine"));
}

/// `docs/cloth.md` §3: each preset's monochrome albedo is the D65/10° Y-weighted
/// mean of its spectral one, which the simulator uses channel by channel.
#[test]
fn the_presets_monochrome_albedos_are_the_y_weighted_means_of_their_spectra() {
    use gonio::brdf::cloth::preset_albedo_spectra;
    use gonio::color::{Colorimetry, Weights};
    let w = Weights::new(Colorimetry::default());
    for name in PRESETS {
        let f = Fabric::preset(name).unwrap();
        let spectra = preset_albedo_spectra(name).unwrap();
        for (j, spectrum) in spectra.iter().enumerate() {
            let channels: Vec<f64> = (0..41)
                .map(|i| crate::common::interpolate(spectrum, 380.0 + 10.0 * f64::from(i)))
                .collect();
            let mean = w.xyz(&channels).y / 100.0;
            let mono = f.sets[j].albedo;
            assert!((mean - mono).abs() < 1e-6, "{name} set {}: {mean} vs {mono}", j + 1);
        }
    }
}

/// `gonio fit --models sheen,lambert` fits the cloth model, writes it into
/// `fit/` with the others, and the report reads it back.
#[test]
fn a_cloth_model_is_fitted_written_and_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let s = crate::report::clean(tmp.path());
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_gonio"))
            .args(args)
            .arg(&s)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let text = run(&["fit", "--models", "sheen,lambert", "--mode", "joint"]);
    assert!(text.contains("sheen"), "{text}");
    let summary: toml::Table = std::fs::read_to_string(s.join("fit/summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let models: Vec<&str> = summary["fits"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["model"].as_str().unwrap())
        .collect();
    assert!(models.contains(&"sheen"), "{models:?}");
    run(&["report"]);
    let html = std::fs::read_to_string(s.join("report/index.html")).unwrap();
    assert!(html.contains(">sheen<"), "the report's ranking lists sheen");
}
