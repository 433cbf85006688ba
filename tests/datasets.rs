//! Real data in: `gonio fit` reads ALTA text data, MERL tables, ASTM E1392 tables and
//! plain CSV; each reader's rows, its round trip through `gonio export`, its malformed
//! files refused at file and line, and the real tape fitted with its peaks located.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use gonio::units::Vec3;

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

/// The real measurement: grey retro-reflective tape, ALTA text data (data/README.md).
fn tape() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/real/retro-gray-tape.dat")
}

fn ok(out: Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// A copy of the clean golden session, fitted with `models` jointly and exported as `format`.
fn exported_clean(tmp: &Path, models: &str, format: &str) -> PathBuf {
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean");
    let to = tmp.join("clean");
    std::fs::create_dir_all(&to).unwrap();
    for f in ["manifest.toml", "measurements.csv", "raw.csv", "transcript.log"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    ok(gonio()
        .arg("fit")
        .arg(&to)
        .args(["--models", models, "--mode", "joint", "--restarts", "1"])
        .output()
        .unwrap());
    ok(gonio()
        .arg("export")
        .arg(&to)
        .args(["--format", format])
        .output()
        .unwrap());
    to
}

#[test]
fn the_tape_is_read_with_alta_s_geometry_and_its_cosine_factor_removed() {
    let input = gonio::dataset::read(&tape(), 90.0).unwrap();
    assert_eq!(input.source.rows, 7405);
    // Its first three rows lie at θv = 90°, where a cosine-weighted value has no f_r
    // (86 rows in all).
    assert_eq!(input.data.excluded_invalid, 86);
    // The fourth: θl 15°, (x, y) = (−1.51843644923507, 1.86e-16), value 0.00403158.
    let (x, y): (f64, f64) = (-1.518_436_449_235_066_6, 0.000_000_000_000_000_185_954_833_726_439_67);
    let s = input.data.samples[0];
    let (ti, pi) = s.l.to_polar_deg();
    let (to, po) = s.v.to_polar_deg();
    assert!((ti - 15.0).abs() < 1e-9 && pi.abs() < 1e-9, "{ti} {pi}");
    assert!((to - x.hypot(y).to_degrees()).abs() < 1e-9, "{to}");
    assert!((po - y.atan2(x).to_degrees().rem_euclid(360.0)).abs() < 1e-9, "{po}");
    let want = 0.004_031_58 / x.hypot(y).cos();
    assert!((s.y - want).abs() < 1e-12 * want, "{} vs {want}", s.y);
    assert!(
        input.source.units.contains("cosine factor removed"),
        "{}",
        input.source.units
    );
    assert!(input.source.channel.contains("monochrome"), "{}", input.source.channel);
}

#[test]
fn the_tape_is_fitted_and_its_retro_peak_and_specular_lobe_located_per_incidence() {
    let tmp = tempfile::tempdir().unwrap();
    let text = ok(gonio()
        .arg("fit")
        .arg(tape())
        .args([
            "--models",
            "lambert,ward-iso",
            "--mode",
            "joint",
            "--restarts",
            "1",
            "--out",
        ])
        .arg(tmp.path())
        .output()
        .unwrap());
    assert!(
        text.contains("input: ALTA text data (#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI"),
        "{text}"
    );
    assert!(text.contains("channel: monochrome"), "{text}");
    assert!(
        text.contains("units: f_r = value / cos θv, sr⁻¹: cosine factor removed"),
        "{text}"
    );
    assert!(
        text.contains("fitted 7061 samples (86 left out as invalid, 258 beyond 80°)"),
        "{text}"
    );
    assert_eq!(text.matches("retro peak at").count(), 3, "{text}");
    let summary: toml::Table = std::fs::read_to_string(tmp.path().join("summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        summary["input"]["format"]
            .as_str()
            .unwrap()
            .starts_with("ALTA text data")
    );
    let features = summary["features"].as_array().unwrap();
    let incidences: Vec<f64> = features
        .iter()
        .map(|f| f["theta_i_deg"].as_float().unwrap().round())
        .collect();
    assert_eq!(incidences, [15.0, 30.0, 60.0]);
    let num = |t: &toml::Value, k: &str| t[k].as_float().unwrap();
    for f in features {
        assert!(f["out_of_plane"].as_integer().unwrap() > 1000, "{f:?}");
        // The retro peak: on the source, sharp, about 3° wide, far above its background.
        let r = &f["retro"];
        assert!(num(r, "offset_deg") <= 1.5, "{r:?}");
        assert!((2.0..=4.0).contains(&num(r, "fwhm_deg")), "{r:?}");
        assert!(num(r, "fr") > 20.0 * num(r, "background"), "{r:?}");
        // The specular lobe: at the mirror direction, broad.
        let s = &f["specular"];
        assert!(num(s, "offset_deg") <= 3.0, "{s:?}");
        assert!((10.0..=30.0).contains(&num(s, "fwhm_deg")), "{s:?}");
        assert!(num(r, "fwhm_deg") < num(s, "fwhm_deg") / 3.0);
    }
}

/// (θh, θd, φd) of a pair of directions, MERL's way (without folding φd).
fn half_difference(l: Vec3, v: Vec3) -> (f64, f64, f64) {
    let h = l.plus(v).normalized();
    let (th, ph) = (h.z.acos(), h.y.atan2(h.x));
    let r = l.rotate_z(-ph.to_degrees());
    let (s, c) = (-th).sin_cos();
    let d = Vec3::new(c * r.x + s * r.z, r.y, -s * r.x + c * r.z);
    (th, d.z.clamp(-1.0, 1.0).acos(), d.y.atan2(d.x))
}

#[test]
fn a_merl_export_reads_back_as_the_fitted_model_in_y_and_its_colour_in_xyz() {
    let tmp = tempfile::tempdir().unwrap();
    let s = exported_clean(tmp.path(), "silk-ward,lambert", "merl");
    let input = gonio::dataset::read(&s.join("export/silk-ward.binary"), 90.0).unwrap();
    assert_eq!(input.source.channel, "Y from RGB (linear sRGB, D65)");
    assert_eq!(input.source.rows, 90 * 90 * 180);
    let data = gonio::report::data::SessionData::load(&s).unwrap();
    let silk = data.fits.iter().find(|f| f.model.name() == "silk-ward").unwrap();
    let k = gonio::report::export::rgb_factors(&data, gonio::report::white(&data));
    let m = gonio::color::srgb_to_xyz();
    let chroma = m.map(|r| r[0] * k[0] + r[1] * k[1] + r[2] * k[2]);
    let samples = &input.data.samples;
    assert!(samples.len() > 500_000, "{}", samples.len());
    assert_eq!(
        samples.len() + input.data.excluded_invalid + input.data.excluded_grazing,
        90 * 90 * 180
    );
    for s in samples.iter().step_by(997) {
        let (th, td, pd) = half_difference(s.l, s.v);
        let want = gonio::report::export::merl_value(silk, th, td, pd, data.max_theta());
        assert!((s.y - want).abs() <= 1e-9 * want.abs().max(1e-3), "{s:?}: {want}");
        let xyz = s.xyz.unwrap();
        for c in [0, 2] {
            assert!((xyz[c] - chroma[c] * s.y).abs() <= 1e-9 * s.y.max(1e-3), "{xyz:?}");
        }
    }
}

/// A MERL table with `f_r` in every channel where θh < 10 cells and θd < 30 cells, else invalid.
fn small_merl(path: &Path, fr: f64) {
    use gonio::report::export::merl::{DIMS, Table, index};
    let n = DIMS[0] * DIMS[1] * DIMS[2];
    let mut table = Table {
        rgb: [vec![-1.0; n], vec![-1.0; n], vec![-1.0; n]],
    };
    for i in 0..10 {
        for j in 0..30 {
            for k in 0..DIMS[2] {
                for c in 0..3 {
                    table.rgb[c][index(i, j, k)] = fr;
                }
            }
        }
    }
    let mut bytes = Vec::new();
    table.write(&mut bytes).unwrap();
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn a_small_merl_table_is_fitted_in_y_and_in_xyz() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("grey.binary");
    // A grey Lambertian surface of albedo 0.3.
    small_merl(&path, 0.3 / std::f64::consts::PI);
    for channel in ["Y", "XYZ"] {
        let text = ok(gonio()
            .arg("fit")
            .arg(&path)
            .args([
                "--models",
                "lambert",
                "--mode",
                "joint",
                "--restarts",
                "1",
                "--channel",
                channel,
            ])
            .output()
            .unwrap());
        assert!(text.contains("input: MERL binary table"), "{text}");
        assert!(text.contains("channel: Y from RGB"), "{text}");
        assert!(text.contains("fitted 54000 samples"), "{text}");
        assert!(text.contains("rho_d=0.3000"), "{channel}: {text}");
    }
}

#[test]
fn an_astm_export_reads_back_as_the_session_s_rows() {
    let tmp = tempfile::tempdir().unwrap();
    let s = exported_clean(tmp.path(), "lambert", "astm");
    let table = gonio::dataset::read(&s.join("export/astm-e1392.csv"), 80.0).unwrap();
    let session = gonio::dataset::read(&s, 80.0).unwrap();
    assert_eq!(table.source.format, "ASTM E1392-style table");
    assert!(
        table.source.channel.starts_with("CIE Y channel"),
        "{}",
        table.source.channel
    );
    let (a, b) = (&table.data.samples, &session.data.samples);
    assert_eq!(a.len(), 36);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        // The table prints angles to 1e-4° and f_r to seven significant digits.
        assert!(x.l.plus(y.l.scale(-1.0)).norm() < 1e-5 && x.v.plus(y.v.scale(-1.0)).norm() < 1e-5);
        assert!((x.y - y.y).abs() <= 1e-6 * y.y, "{} vs {}", x.y, y.y);
        assert_eq!(x.orientation, y.orientation);
    }
}

#[test]
fn a_plain_csv_with_other_spellings_and_xyz_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("plain.csv");
    std::fs::write(
        &p,
        "# measured elsewhere\nTheta_i,phi_i,theta_out,phi_v,f_r,X,Y,Z\n30,0,20,180,0.2,60,62,70\n45,0,10,90,nan,1,1,1\n",
    )
    .unwrap();
    let input = gonio::dataset::read(&p, 80.0).unwrap();
    assert_eq!(input.source.format, "plain CSV");
    assert_eq!(input.data.excluded_invalid, 1);
    let s = input.data.samples[0];
    let (to, po) = s.v.to_polar_deg();
    assert!((to - 20.0).abs() < 1e-9 && (po - 180.0).abs() < 1e-9);
    assert_eq!(s.y, 0.2);
    let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
    assert_eq!(s.xyz, Some([to_fr(60.0), to_fr(62.0), to_fr(70.0)]));
}

/// `gonio fit` of a file named `name` holding `bytes`: it exits 2 and stderr has `want`.
fn refused(name: &str, bytes: &[u8], want: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    let out = gonio()
        .arg("fit")
        .arg(&p)
        .args(["--models", "lambert"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {err}");
    assert!(err.contains(&format!("{}{want}", p.display())), "{name}: {err}");
}

#[test]
fn malformed_files_of_each_format_are_refused_naming_file_and_line() {
    refused(
        "bad.dat",
        b"#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.26 -1.5 0 0.1\n0.26 -1.5 zero 0.1\n",
        ":4: column 3 is \"zero\", not a number",
    );
    refused("notalta.dat", b"theta,phi\n1,2\n", ":1: a data row before #DIM");
    refused(
        "bad.csv",
        b"# after ASTM E1392\ntheta_i_deg,theta_s_deg,brdf_sr\n30,10,0.1\n30,x,0.1\n",
        ":4: theta_s_deg is \"x\", not a number",
    );
    refused(
        "plain.csv",
        b"theta_i,phi_i,theta_o,phi_o,f_r\n30,0,95,180,0.1\n",
        ":2: theta_o is 95",
    );
    // MERL: a header of other dimensions, and a table cut short.
    let mut header = Vec::new();
    for d in [90i32, 90, 90] {
        header.extend_from_slice(&d.to_le_bytes());
    }
    refused(
        "dims.binary",
        &header,
        ": header field 3 (the φd count, bytes 8–11) is 90, not 180",
    );
    let mut short = Vec::new();
    for d in [90i32, 90, 180] {
        short.extend_from_slice(&d.to_le_bytes());
    }
    short.extend_from_slice(&[0u8; 8 * 1000]);
    refused(
        "short.binary",
        &short,
        ": 8012 bytes; a 90 × 90 × 180 table needs 34992012: it ends at offset 8012, in the red block at cell 1000",
    );
}
