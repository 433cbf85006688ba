//! `gonio report`: the page and every figure are well-formed and self-contained, the
//! preview shows the fitted model, and a session with something missing still reports.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn run(args: &[&str], path: &Path) -> Output {
    let out = gonio().args(args).arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A copy of the clean golden session (36 points, ψ 0° and 90°).
pub fn clean(tmp: &Path) -> PathBuf {
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean");
    let to = tmp.join("clean");
    std::fs::create_dir_all(&to).unwrap();
    for f in ["manifest.toml", "measurements.csv", "raw.csv", "transcript.log"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    to
}

/// Parses an XHTML page (its `<!DOCTYPE html>` is a DTD to an XML parser).
fn xhtml(text: &str) -> roxmltree::Document<'_> {
    let opt = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..roxmltree::ParsingOptions::default()
    };
    roxmltree::Document::parse_with_options(text, opt).expect("the page is well-formed XML")
}

fn no_external_references(text: &str, what: &str) {
    for pat in [
        "href=\"http",
        "src=\"http",
        "href='http",
        "src='http",
        "url(http",
        "@import",
    ] {
        assert!(!text.contains(pat), "{what} references something outside: {pat}");
    }
}

#[test]
fn the_report_is_well_formed_self_contained_and_has_every_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    run(&["fit", "--models", "silk-ward,lambert,phong", "--mode", "both"], &s);
    let out = run(&["report"], &s);
    assert!(String::from_utf8_lossy(&out.stdout).contains("report in"));
    let dir = s.join("report");
    let html = std::fs::read_to_string(dir.join("index.html")).unwrap();
    no_external_references(&html, "index.html");
    let doc = xhtml(&html);
    let names = [
        "curves-psi0-linear",
        "curves-psi0-log",
        "curves-psi90-linear",
        "curves-psi90-log",
        "curves-psi0-inc30-linear",
        "curves-psi90-inc60-log",
        "ranking-joint",
        "metrics-joint",
        "metrics-psi0",
        "metrics-psi90",
        "convergence-joint",
        "convergence-psi0",
        "polar-inc30",
        "polar-inc60",
        "residuals-silk-ward",
        "residuals-phong",
        "swatches",
    ];
    for name in names {
        let fig = doc
            .descendants()
            .find(|n| n.attribute("id") == Some(name))
            .unwrap_or_else(|| panic!("no figure {name}"));
        let svg = fig.children().find(|n| n.tag_name().name() == "svg").expect(name);
        assert!(
            svg.descendants().filter(|n| n.is_element()).count() > 50,
            "{name} is nearly empty"
        );
        let text = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        no_external_references(&text, name);
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{name}.svg: {e}"));
        let png = image::open(dir.join(format!("{name}.png"))).unwrap();
        assert_eq!((png.width(), png.height()), (900, 560), "{name}.png");
    }
    // One incidence's curves show every joint fit.
    let one = std::fs::read_to_string(dir.join("curves-psi0-inc30-linear.svg")).unwrap();
    let one = roxmltree::Document::parse(&one).unwrap();
    for m in ["silk-ward", "lambert", "phong"] {
        let labelled = one
            .descendants()
            .any(|n| n.is_text() && n.text().is_some_and(|t| t.trim() == m));
        assert!(labelled, "curves-psi0-inc30-linear lacks {m}");
    }
    let preview = image::open(dir.join("preview.png")).unwrap();
    assert_eq!((preview.width(), preview.height()), (3 * 256, 256));
    assert!(html.contains("src=\"data:image/png;base64,"));
    for want in ["GSP-SIM 1.0.0 SN0001", "pressed PTFE", "D65/10°", "run 1"] {
        assert!(html.contains(want), "the metadata lacks {want}");
    }
}

/// The test's own evaluation of a pixel: orthographic camera on +z, the light above-left,
/// the warp along the image's x axis projected onto the sphere.
fn pixel(x: u32, y: u32) -> (gonio::units::Vec3, gonio::units::Vec3) {
    use gonio::units::Vec3;
    let size = 256.0;
    let (u, v) = (
        (f64::from(x) + 0.5) / size * 2.0 - 1.0,
        1.0 - (f64::from(y) + 0.5) / size * 2.0,
    );
    let n = [u, v, (1.0 - u * u - v * v).sqrt()];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let t = {
        let t = [1.0 - n[0] * n[0], -n[0] * n[1], -n[0] * n[2]];
        let k = dot(t, t).sqrt();
        [t[0] / k, t[1] / k, t[2] / k]
    };
    let b = [
        n[1] * t[2] - n[2] * t[1],
        n[2] * t[0] - n[0] * t[2],
        n[0] * t[1] - n[1] * t[0],
    ];
    let light = {
        let l = [-0.35, 0.45, 0.82];
        let k = dot(l, l).sqrt();
        [l[0] / k, l[1] / k, l[2] / k]
    };
    let local = |d: [f64; 3]| Vec3::new(dot(d, t), dot(d, b), dot(d, n));
    (local(light), local([0.0, 0.0, 1.0]))
}

#[test]
fn the_preview_shows_the_fitted_silk_ward_at_each_pixels_geometry() {
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    run(&["fit", "--models", "silk-ward,lambert", "--mode", "joint"], &s);
    run(&["report"], &s);
    let summary: toml::Table = std::fs::read_to_string(s.join("fit/summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let fit = summary["fits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["model"].as_str() == Some("silk-ward"))
        .unwrap();
    let m = gonio::brdf::models::model("silk-ward").unwrap();
    let p: Vec<f64> = m
        .params()
        .iter()
        .map(|q| fit["params"][q.name].as_float().unwrap())
        .collect();
    let data = gonio::report::data::SessionData::load(&s).unwrap();
    let white = gonio::color::Weights::new(gonio::color::Colorimetry::default()).white;
    let (xr, zr) = gonio::report::render::chromaticity(&data.points, [white.x, white.y, white.z]);
    let img = image::open(s.join("report/preview.png")).unwrap().to_rgb8();
    for (x, y) in [(128, 128), (90, 80), (170, 150), (60, 160), (200, 60)] {
        let (l, v) = pixel(x, y);
        let value = std::f64::consts::PI * m.eval(&p, l, v) * l.z.max(0.0);
        let want = gonio::report::render::srgb(value, xr, zr);
        let got = img.get_pixel(x, y).0;
        for c in 0..3 {
            assert!(got[c].abs_diff(want[c]) <= 1, "pixel ({x}, {y}): {got:?} vs {want:?}");
        }
    }
}

#[test]
fn a_session_without_fits_or_end_or_second_orientation_still_reports_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    // Interrupted and never fitted: the first 10 rows of the clean session.
    let s = clean(tmp.path());
    let text = std::fs::read_to_string(s.join("measurements.csv")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            l.split(',')
                .next()
                .unwrap()
                .parse::<u64>()
                .ok()
                .is_none_or(|seq| seq <= 10)
        })
        .collect();
    std::fs::write(s.join("measurements.csv"), kept.join("\n") + "\n").unwrap();
    let mut m: toml::Table = std::fs::read_to_string(s.join("manifest.toml"))
        .unwrap()
        .parse()
        .unwrap();
    m.insert("status".into(), "interrupted".into());
    m.insert("points_measured".into(), 10.into());
    std::fs::write(s.join("manifest.toml"), toml::to_string(&m).unwrap()).unwrap();
    run(&["report"], &s);
    let html = std::fs::read_to_string(s.join("report/index.html")).unwrap();
    xhtml(&html);
    assert!(html.contains("has not been fitted"), "{html}");
    assert!(html.contains("10 of 36 planned points"), "{html}");
    // Ten rows are all at ψ 0°: a single orientation, said so.
    assert!(html.contains("Only one sample orientation"), "{html}");
    assert!(s.join("report/curves-psi0-linear.svg").exists());
    assert!(!s.join("report/curves-psi90-linear.svg").exists());
    assert!(html.contains("No joint fits, so no residual maps."), "{html}");
}

#[test]
fn exports_round_trip_and_name_what_they_hold() {
    use gonio::report::export::merl;
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    run(&["fit", "--models", "silk-ward,lambert", "--mode", "joint"], &s);
    let export = |format: &str| {
        let out = gonio()
            .arg("export")
            .arg(&s)
            .args(["--format", format])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{format}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    for f in ["toml", "json", "merl", "explorer", "astm"] {
        export(f);
    }
    let data = gonio::report::data::SessionData::load(&s).unwrap();
    let silk = data.fits.iter().find(|f| f.model.name() == "silk-ward").unwrap();

    // MERL: the standard header, and the model's values at the grid's geometries.
    let bytes = std::fs::read(s.join("export/silk-ward.binary")).unwrap();
    let dims: Vec<i32> = bytes[..12]
        .chunks(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(dims, [90, 90, 180]);
    assert_eq!(bytes.len(), 12 + 3 * 90 * 90 * 180 * 8);
    let table = merl::Table::read(&bytes[..]).unwrap();
    let mut checked = 0;
    for (i, j, kk) in [
        (10, 20, 30),
        (45, 45, 90),
        (0, 0, 0),
        (60, 10, 179),
        (89, 5, 7),
        (30, 80, 100),
    ] {
        let (th, td, pd) = merl::cell_angles(i, j, kk);
        let want = gonio::report::export::merl_value(silk, th, td, pd);
        if want < 0.0 {
            assert_eq!(table.rgb[1][merl::index(i, j, kk)], -1.0);
            continue;
        }
        let k = gonio::report::export::rgb_factors(&data, gonio::report::white(&data));
        for (c, block) in table.rgb.iter().enumerate() {
            let (got, want) = (block[merl::index(i, j, kk)], k[c] * want);
            assert!(
                (got - want).abs() <= 1e-12 * want.abs(),
                "({i},{j},{kk}) channel {c}: {got} vs {want}"
            );
        }
        checked += 1;
    }
    assert!(checked >= 4);

    // BRDF Explorer: the fitted values are the parameters' defaults, and there is a shader.
    let brdf = std::fs::read_to_string(s.join("export/silk-ward.brdf")).unwrap();
    assert!(brdf.starts_with("analytic") && brdf.contains("vec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)"));
    for (q, v) in silk.model.params().iter().zip(&silk.params) {
        assert!(
            brdf.contains(&format!("float {} {} {} {v}\n", q.name, q.lo, q.hi)),
            "{}",
            q.name
        );
    }

    // TOML and JSON carry every fit.
    let t: toml::Table = std::fs::read_to_string(s.join("export/params.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(t["fits"].as_array().unwrap().len(), data.fits.len());
    let j = std::fs::read_to_string(s.join("export/params.json")).unwrap();
    assert!(j.contains("\"model\": \"silk-ward\"") && j.contains("\"alpha_y\""));

    // ASTM table: a row per measurement, the header naming the channel.
    let astm = std::fs::read_to_string(s.join("export/astm-e1392.csv")).unwrap();
    assert!(astm.contains("# wavelength: CIE Y channel, D65/10°"));
    assert_eq!(astm.lines().filter(|l| !l.starts_with('#')).count(), 1 + 36);

    let bad = gonio()
        .arg("export")
        .arg(&s)
        .args(["--format", "obj"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("the formats are: toml, json, merl, explorer, astm"));
}

#[test]
fn a_damaged_row_is_named_by_its_line() {
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    let text = std::fs::read_to_string(s.join("measurements.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[19].push_str(",extra,fields");
    std::fs::write(s.join("measurements.csv"), lines.join("\n") + "\n").unwrap();
    let out = gonio().arg("report").arg(&s).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("measurements.csv:20:"), "{err}");
}
