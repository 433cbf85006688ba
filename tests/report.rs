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

/// Width and height of an SVG document.
fn svg_size(doc: &roxmltree::Document<'_>) -> (u32, u32) {
    let root = doc.root_element();
    let num = |k: &str| {
        root.attribute(k)
            .and_then(|v| v.trim_end_matches("px").parse().ok())
            .unwrap()
    };
    (num("width"), num("height"))
}

/// The points of a polyline.
fn points(n: &roxmltree::Node<'_, '_>) -> Vec<(f64, f64)> {
    n.attribute("points")
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| {
            let (x, y) = p.split_once(',')?;
            Some((x.parse().ok()?, y.parse().ok()?))
        })
        .collect()
}

/// The colour an element is drawn in: its stroke, or its fill when it has no stroke.
fn colour(n: &roxmltree::Node<'_, '_>) -> Option<String> {
    n.attribute("stroke")
        .filter(|c| *c != "none")
        .or_else(|| n.attribute("fill").filter(|c| *c != "none"))
        .map(str::to_uppercase)
}

/// Each legend entry of a figure: its label and its key's colour and element.
/// Legends sit in the column of width 240 at the right, their text 44 px in.
fn legend_entries(doc: &roxmltree::Document<'_>) -> Vec<(String, String, String)> {
    let (w, _) = svg_size(doc);
    let x0 = f64::from(w) - 240.0;
    let mut out = Vec::new();
    let elements: Vec<roxmltree::Node<'_, '_>> = doc.descendants().filter(|n| n.is_element()).collect();
    for (i, n) in elements.iter().enumerate() {
        let at = n.attribute("x").and_then(|x| x.parse::<f64>().ok());
        if n.tag_name().name() != "text" || at != Some(x0 + 44.0) || i == 0 {
            continue;
        }
        let key = &elements[i - 1];
        let label = n.text().unwrap_or_default().trim().to_string();
        out.push((
            label,
            colour(key).unwrap_or_default(),
            key.tag_name().name().to_string(),
        ));
    }
    out
}

/// Whether an element outside the legend column is drawn in `colour`.
fn drawn_in(doc: &roxmltree::Document<'_>, colour_of: &str) -> bool {
    let (w, _) = svg_size(doc);
    let x0 = f64::from(w) - 240.0;
    doc.descendants().filter(|n| n.is_element()).any(|n| {
        let x = match n.tag_name().name() {
            "polyline" | "polygon" => points(&n).first().map(|p| p.0),
            "circle" => n.attribute("cx").and_then(|v| v.parse().ok()),
            "rect" => n.attribute("x").and_then(|v| v.parse().ok()),
            "line" => n.attribute("x1").and_then(|v| v.parse().ok()),
            _ => None,
        };
        x.is_some_and(|x: f64| x < x0) && colour(&n).as_deref() == Some(colour_of)
    })
}

/// A session fitted with three models, both ways, and its report's directory.
fn reported(tmp: &Path) -> PathBuf {
    let s = clean(tmp);
    run(&["fit", "--models", "silk-ward,lambert,phong", "--mode", "both"], &s);
    run(&["report"], &s);
    s.join("report")
}

#[test]
fn polar_plots_have_equal_scales_and_mark_the_source_and_mirror_directions() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = reported(tmp.path());
    for inc in [30.0f64, 60.0] {
        let text = std::fs::read_to_string(dir.join(format!("polar-inc{inc:.0}.svg"))).unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap();
        let lines: Vec<(String, Vec<(f64, f64)>)> = doc
            .descendants()
            .filter(|n| n.tag_name().name() == "polyline")
            .map(|n| (colour(&n).unwrap_or_default(), points(&n)))
            .collect();
        // Each ring is a half circle from θv −90° to +90°: as wide as it is high.
        let rings: Vec<&Vec<(f64, f64)>> = lines
            .iter()
            .filter(|(c, p)| c == "#CDCDCD" && p.len() > 100)
            .map(|l| &l.1)
            .collect();
        assert!(rings.len() >= 2, "polar-inc{inc}: {} rings", rings.len());
        for ring in rings {
            let (a, b) = (ring[0], *ring.last().unwrap());
            let centre = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
            let top = ring.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let (rx, ry) = ((b.0 - a.0) / 2.0, centre.1 - top);
            assert!(
                (rx - ry).abs() <= 1.5,
                "polar-inc{inc}: a ring {rx} px wide and {ry} px high"
            );
        }
        // The source at −θi, the mirror at +θi, from the origin.
        for (c, want) in [("#E60000", -inc), ("#3C3C3C", inc)] {
            let seg = doc
                .descendants()
                .filter(|n| matches!(n.tag_name().name(), "polyline" | "line"))
                .filter(|n| colour(n).as_deref() == Some(c))
                .find(|n| {
                    let x = points(n)
                        .first()
                        .map(|p| p.0)
                        .or_else(|| n.attribute("x1").and_then(|v| v.parse().ok()));
                    x.is_some_and(|x| x < f64::from(svg_size(&doc).0) - 240.0)
                })
                .unwrap_or_else(|| panic!("polar-inc{inc}: no line of {c}"));
            let p = if seg.tag_name().name() == "line" {
                let v = |k: &str| seg.attribute(k).unwrap().parse::<f64>().unwrap();
                vec![(v("x1"), v("y1")), (v("x2"), v("y2"))]
            } else {
                points(&seg)
            };
            let (o, e) = (p[0], *p.last().unwrap());
            let angle = (e.0 - o.0).atan2(o.1 - e.1).to_degrees();
            assert!(
                (angle - want).abs() < 1.0,
                "polar-inc{inc}: {c} at {angle:.1}°, not {want}°"
            );
        }
    }
}

#[test]
fn curves_break_where_nothing_was_measured_and_legends_name_drawn_series_in_one_colour_per_model() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = reported(tmp.path());
    let mut model_colours: std::collections::HashMap<String, String> = std::collections::HashMap::new();
    let mut figures = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "svg") {
            continue;
        }
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap();
        for (label, c, key) in legend_entries(&doc) {
            assert!(
                drawn_in(&doc, &c),
                "{name}: the legend's {label} ({key} {c}) matches nothing drawn"
            );
            let model = label.split(" ψ").next().unwrap();
            if gonio::brdf::models::any_model(model).is_ok() {
                let was = model_colours.entry(model.to_string()).or_insert_with(|| c.clone());
                assert_eq!(*was, c, "{name}: {model} changes colour");
            }
        }
        figures += 1;
        if !name.starts_with("curves-") {
            continue;
        }
        // A model's curve is sampled every 0.5° or finer: a step wider than 5 px
        // (about 3.5°) would be a line drawn across a gap in the data.
        let (w, _) = svg_size(&doc);
        let mut curves = 0;
        for n in doc.descendants().filter(|n| n.tag_name().name() == "polyline") {
            let c = colour(&n).unwrap_or_default();
            let p = points(&n);
            if !model_colours.values().any(|m| *m == c) || p.first().is_none_or(|q| q.0 > f64::from(w) - 240.0) {
                continue;
            }
            curves += 1;
            for s in p.windows(2) {
                assert!(
                    (s[1].0 - s[0].0).abs() <= 5.0,
                    "{name}: a curve steps from {:?} to {:?}",
                    s[0],
                    s[1]
                );
            }
        }
        assert!(curves > 0, "{name}: no model curves");
    }
    assert!(figures > 10, "{figures} figures");
    for m in ["silk-ward", "lambert", "phong"] {
        assert!(model_colours.contains_key(m), "no legend names {m}");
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
        "ranking-joint",
        "ranking-psi0",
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
        "spectra-inc30",
        "goniocolour-psi0",
        "goniocolour-psi90",
        "de00-orientations",
        "albedo-joint",
        "params-psi-silk-ward",
        "params-psi-phong",
        "hemisphere-inc30",
        "lobe-inc30",
        "slice-joint",
    ];
    for name in names {
        let fig = doc
            .descendants()
            .find(|n| n.attribute("id") == Some(name))
            .unwrap_or_else(|| panic!("no figure {name}"));
        let svg = fig.children().find(|n| n.tag_name().name() == "svg").expect(name);
        assert!(
            svg.descendants().filter(|n| n.is_element()).count() > 25,
            "{name} is nearly empty"
        );
        let text = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        no_external_references(&text, name);
        let parsed = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{name}.svg: {e}"));
        let png = image::open(dir.join(format!("{name}.png"))).unwrap();
        assert_eq!((png.width(), png.height()), svg_size(&parsed), "{name}.png");
    }
    // The curves show every joint fit asked for here (three: the best three).
    let one = std::fs::read_to_string(dir.join("curves-psi0-linear.svg")).unwrap();
    let one = roxmltree::Document::parse(&one).unwrap();
    for m in ["silk-ward", "lambert", "phong"] {
        let labelled = one
            .descendants()
            .any(|n| n.is_text() && n.text().is_some_and(|t| t.trim() == m));
        assert!(labelled, "curves-psi0-linear lacks {m}");
    }
    // convergence.csv carries the final polish after the GA, down to the fit's cost.
    let conv = std::fs::read_to_string(s.join("fit/convergence.csv")).unwrap();
    let polish: Vec<f64> = conv
        .lines()
        .filter(|l| l.starts_with("joint,silk-ward,") && l.ends_with(",polish"))
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert!(
        polish.len() >= 2 && polish.windows(2).all(|w| w[1] < w[0]),
        "{polish:?}"
    );
    let summary: toml::Table = std::fs::read_to_string(s.join("fit/summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let log = summary["fits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["model"].as_str() == Some("silk-ward") && f["group"].as_str() == Some("joint"))
        .unwrap()["log"]
        .as_float()
        .unwrap();
    assert!(
        (polish.last().unwrap() - log).abs() <= 1e-9 * log,
        "{polish:?} against {log}"
    );
    // The hemispherical map marks every row of its incidence, over the fit drawn as an embedded PNG.
    let hemi = std::fs::read_to_string(dir.join("hemisphere-inc30.svg")).unwrap();
    assert!(
        hemi.contains("href=\"data:image/png;base64,"),
        "the map's raster is not a PNG data URI"
    );
    let hemi = roxmltree::Document::parse(&hemi).unwrap();
    let dots = hemi
        .descendants()
        .filter(|n| {
            n.tag_name().name() == "circle" && n.attribute("r") == Some("2") && colour(n).as_deref() == Some("#000000")
        })
        .count();
    let rows = std::fs::read_to_string(s.join("measurements.csv")).unwrap();
    let at30 = rows
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .filter(|l| {
            l.split(',')
                .nth(3)
                .and_then(|v| v.parse::<f64>().ok())
                .is_some_and(|v| v.round() == 30.0)
        })
        .count();
    assert_eq!(dots, at30, "dots on the θi 30° map against its rows");
    // The spectra are those of the rows nearest the mirror, retro and normal views.
    let data = gonio::report::data::SessionData::load(&s).unwrap();
    let keys = gonio::report::figures::key_geometries(&data, 0.0, 30.0);
    let near = |name: &str, v: f64| {
        let (_, p, i) = keys
            .iter()
            .find(|k| k.0.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} in {keys:?}"));
        let others = data
            .points
            .iter()
            .filter(|q| q.orientation == 0.0 && q.inc.round() == 30.0);
        assert!(
            others.into_iter().all(|q| (q.rcv - v).abs() >= (p.rcv - v).abs()),
            "{name}"
        );
        assert_eq!(data.spectra[*i].len(), data.wavelengths.len());
    };
    near("mirror", 30.0);
    near("normal view", 0.0);
    // The page says what the data are, what the channel makes of ΔE00, and has its contents.
    for want in [
        "<strong>Simulated</strong>",
        "ΔE00 here measures differences of lightness only",
        "<nav><h2>Contents</h2>",
        "role=\"tablist\"",
    ] {
        assert!(html.contains(want), "the page lacks {want}");
    }
    let preview = image::open(dir.join("preview.png")).unwrap();
    let side = gonio::report::scene::SIZE;
    assert_eq!((preview.width(), preview.height()), (3 * side, side));
    assert!(html.contains("src=\"data:image/png;base64,"));
    for want in ["GSP-SIM 1.0.0 SN0001", "pressed PTFE", "D65/10°", "run 1"] {
        assert!(html.contains(want), "the metadata lacks {want}");
    }
}

/// The test's own shading of a render pixel: Σ over the lights above the surface
/// of f_r E cos θ, the body (the specular albedo set to zero) under every light
/// and the rest under the key light alone, the body times the weave's checker,
/// coloured (body in the sample's chromaticity, specular neutral), ACES, sRGB.
fn render_pixel(
    f: &dyn Fn(&[f64], gonio::units::Vec3, gonio::units::Vec3) -> f64,
    p: &[f64],
    spec: Option<usize>,
    (x, y, psi): (u32, u32, f64),
    (xr, zr): (f64, f64),
) -> Option<[u8; 3]> {
    use gonio::report::scene;
    use gonio::units::Vec3;
    let (t, b, n) = scene::frame(x, y, psi)?;
    let local = |d: Vec3| Vec3::new(d.dot(t), d.dot(b), d.dot(n));
    let v = local(Vec3::new(0.0, 0.0, 1.0));
    let mut body_p = p.to_vec();
    if let Some(i) = spec {
        body_p[i] = 0.0;
    }
    let (mut body, mut specular) = (0.0, 0.0);
    for (k, (d, e)) in scene::lights().iter().copied().enumerate() {
        let l = local(d);
        if l.z <= 0.0 {
            continue;
        }
        let fb = f(&body_p, l, v);
        body += fb * e * l.z;
        if k == 0 {
            specular += (f(p, l, v) - fb).max(0.0) * e * l.z;
        }
    }
    body *= scene::weave(x, y, psi);
    let xyz = [
        body * xr + specular * 0.9505,
        body + specular,
        body * zr + specular * 1.089,
    ];
    Some(gonio::report::render::linear_srgb(xyz).map(|c| {
        let c = c.max(0.0);
        let c = (c * (2.51 * c + 0.03) / (c * (2.43 * c + 0.59) + 0.14)).clamp(0.0, 1.0);
        let g = if c <= 0.003_130_8 {
            12.92 * c
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        };
        (g * 255.0).round() as u8
    }))
}

#[test]
fn the_render_shows_the_fitted_silk_ward_and_the_measurements_at_each_pixels_geometry() {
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
    let spec = m.params().iter().position(|q| q.name == "rho_s");
    let data = gonio::report::data::SessionData::load(&s).unwrap();
    let white = gonio::color::Weights::new(gonio::color::Colorimetry::default()).white;
    let chroma = gonio::report::render::chromaticity(&data.points, [white.x, white.y, white.z]);
    let side = gonio::report::scene::SIZE;
    let img = image::open(s.join("report/preview.png")).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (3 * side, side));
    let rotation = image::open(s.join("report/rotation.png")).unwrap().to_rgb8();
    assert_eq!((rotation.width(), rotation.height()), (4 * side, side));
    let model = |q: &[f64], l, v| m.eval(q, l, v);
    // On the nodes of the sky's grid, where the render is exact.
    let pixels = [(100, 100), (68, 52), (132, 140), (52, 120), (160, 60)];
    for (x, y) in pixels {
        let want = render_pixel(&model, &p, spec, (x, y, 0.0), chroma).unwrap();
        let got = img.get_pixel(x, y).0;
        for c in 0..3 {
            assert!(got[c].abs_diff(want[c]) <= 1, "pixel ({x}, {y}): {got:?} vs {want:?}");
        }
    }
    // The rotation series turns the warp: its panels differ, and the fourth is the model at ψ 90°.
    let best = data.joint()[0];
    let bspec = best
        .model
        .params()
        .iter()
        .position(|q| q.name == "rho_s" || q.name == "ks");
    let bmodel = |q: &[f64], l, v| best.model.eval(q, l, v);
    for (x, y) in pixels {
        let want = render_pixel(&bmodel, &best.params, bspec, (x, y, 90.0), chroma).unwrap();
        let got = rotation.get_pixel(3 * side + x, y).0;
        for c in 0..3 {
            assert!(
                got[c].abs_diff(want[c]) <= 1,
                "rotation pixel ({x}, {y}): {got:?} vs {want:?}"
            );
        }
    }
    // The measured panel (the third) shows the rows interpolated in the sample
    // frame: at each row's own directions the interpolation gives back its f_r
    // (to the read-back angles' few hundredths of a degree), and each pixel is
    // that interpolation at the pixel's geometry.
    use gonio::units::Vec3;
    let measured = gonio::report::render::Measured::new(&data.points);
    for r in data.points.iter().filter(|r| r.fr.is_finite()) {
        let [ti, pi, to, po] = r.geometry;
        let got = measured.eval(Vec3::from_polar_deg(ti, pi), Vec3::from_polar_deg(to, po));
        assert!((got - r.fr).abs() <= 0.02 * r.fr.abs() + 1e-6, "{r:?}: {got}");
    }
    let interpolated = |_: &[f64], l, v| measured.eval(l, v);
    for (x, y) in pixels {
        let want = render_pixel(&interpolated, &[], None, (x, y, 0.0), chroma).unwrap();
        let got = img.get_pixel(2 * side + x, y).0;
        for c in 0..3 {
            assert!(
                got[c].abs_diff(want[c]) <= 1,
                "measured pixel ({x}, {y}): {got:?} vs {want:?}"
            );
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
        let want = gonio::report::export::merl_value(silk, th, td, pd, data.max_theta());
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
    // Nothing beyond the measured angles is tabulated, and the file beside the table says so.
    assert!(data.max_theta() < 81.0);
    let value = |c: (usize, usize, usize), max: f64| {
        let (th, td, pd) = merl::cell_angles(c.0, c.1, c.2);
        gonio::report::export::merl_value(silk, th, td, pd, max)
    };
    let beyond = (0..90)
        .flat_map(|i| (0..90).map(move |j| (i, j, 90)))
        .find(|c| value(*c, 90.0) >= 0.0 && value(*c, data.max_theta()) < 0.0)
        .expect("a cell between the measured angles and the horizon");
    assert_eq!(table.rgb[1][merl::index(beyond.0, beyond.1, beyond.2)], -1.0);
    let side = std::fs::read_to_string(s.join("export/silk-ward.binary.txt")).unwrap();
    for want in ["extrapolation", "are -1 (undefined)", "rho_d = "] {
        assert!(side.contains(want), "the MERL sidecar lacks {want}: {side}");
    }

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

#[test]
fn an_adaptive_session_reports_how_its_points_were_chosen() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    crate::common::adaptive_session(&s, 100, 10, &[]);
    run(&["report"], &s);
    let page = std::fs::read_to_string(s.join("report/index.html")).unwrap();
    xhtml(&page);
    assert!(
        page.contains(
            "a coarse pass, then 2 rounds (81 coarse, 19 residual); stopped because the point budget is spent"
        ),
        "{}",
        page.lines()
            .find(|l| l.contains("coarse pass"))
            .unwrap_or("no adaptive line")
    );
    // A damaged record is named by file and line rather than reported around.
    let record = s.join("adaptive.csv");
    let text = std::fs::read_to_string(&record)
        .unwrap()
        .replacen(",coarse,", ",coarse,,,", 1);
    std::fs::write(&record, text).unwrap();
    let out = gonio().arg("report").arg(&s).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("adaptive.csv:5:"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
