//! The report page: well-formed XHTML (so any XML parser reads it), every figure
//! inline, the preview as an embedded PNG, and nothing fetched from anywhere.

use std::fmt::Write as _;

use base64::Engine as _;

use super::data::SessionData;
use super::figures::Figure;
use crate::session::manifest::{Manifest, Status};

/// What a run that never closed the session did, as far as the files can tell.
const NOT_CLOSED: &str =
    "the last run ended without closing the session (killed, crashed or lost power), or is still measuring";

/// Where the session stands, in words, with why its last run ended.
pub fn status_words(m: &Manifest) -> String {
    let last = m.runs.last();
    match m.status {
        Status::Complete => "complete".into(),
        Status::Interrupted => format!(
            "interrupted ({})",
            last.and_then(|r| r.ended_because.as_deref())
                .unwrap_or("stopped before the end")
        ),
        Status::Running if last.is_none() => "created, never measured".into(),
        Status::Running => NOT_CLOSED.into(),
    }
}

/// Escapes text for XML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The SVG of figure `f` without any XML declaration, ready to inline.
fn inline(f: &Figure) -> &str {
    f.svg.find("<svg").map_or("", |i| &f.svg[i..])
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1000px;color:#222}\
h1{font-weight:500}h2{font-weight:500;border-bottom:1px solid #ccc;margin-top:2em}\
table{border-collapse:collapse;font-size:0.9em}td,th{padding:2px 8px;border-bottom:1px solid #eee;text-align:right}\
td.l,th.l{text-align:left}.note{background:#fff6e0;padding:0.6em 1em;border-left:4px solid #e6a000}\
figure{margin:1em 0}figcaption{color:#555;font-size:0.9em}svg{max-width:100%;height:auto}";

/// The whole page.
pub fn html(data: &SessionData, figs: &[Figure], panels: &[String], preview_png: &[u8]) -> String {
    let m = &data.manifest;
    let mut h = String::new();
    let _ = write!(
        h,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!DOCTYPE html>\n<html xmlns=\"http://www.w3.org/1999/xhtml\" lang=\"en\">\n<head><meta charset=\"UTF-8\"/><title>gonio report: {}</title><style>{STYLE}</style></head>\n<body>\n",
        esc(&m.config.sample.name)
    );
    let _ = writeln!(
        h,
        "<h1>{} — goniospectrophotometric session</h1>",
        esc(&m.config.sample.name)
    );
    if !m.config.sample.description.is_empty() {
        let _ = writeln!(h, "<p>{}</p>", esc(&m.config.sample.description));
    }

    // What the reader should know first: what is missing or incomplete.
    let mut notes = Vec::new();
    if data.fits.is_empty() {
        notes.push(format!(
            "This session has not been fitted: there is no fit/summary.toml. Run <code>gonio fit {}</code> and then <code>gonio report</code> again for the model curves, ranking and convergence.",
            esc(&data.dir.display().to_string())
        ));
    } else if data.joint().is_empty() {
        notes.push(
            "There are no joint fits (only per-orientation ones): the curves and preview show the measurements alone."
                .into(),
        );
    }
    // The rows on disk, not the manifest's count: that is saved only when a
    // run ends, so a killed run's rows are missing from it.
    let measured = data.points.len();
    if measured < m.points_planned || m.status != Status::Complete {
        notes.push(format!(
            "The sweep is incomplete: {measured} of {} planned points were measured ({}); resume it with <code>gonio sweep --resume</code>.",
            m.points_planned,
            esc(&status_words(m))
        ));
    }
    if data.orientations().len() == 1 {
        notes.push("Only one sample orientation was measured, so anisotropy (the yarn axis φ0) is not determined by these data.".into());
    }
    for n in &notes {
        let _ = writeln!(h, "<p class=\"note\">{n}</p>");
    }

    let _ = writeln!(h, "<h2>Preview</h2>");
    let b64 = base64::engine::general_purpose::STANDARD.encode(preview_png);
    let _ = writeln!(
        h,
        "<figure><img alt=\"rendered spheres\" src=\"data:image/png;base64,{b64}\"/><figcaption>A sphere of the fabric lit by a point light above-left of the camera, warp running left–right; left to right: {}.</figcaption></figure>",
        esc(&panels.join("; "))
    );

    let _ = writeln!(h, "<h2>Model ranking</h2>");
    if data.fits.is_empty() {
        let _ = writeln!(h, "<p>No fits.</p>");
    } else {
        h.push_str(&ranking_table(data));
    }
    for f in figs
        .iter()
        .filter(|f| f.name.starts_with("ranking") || f.name.starts_with("metrics"))
    {
        h.push_str(&figure(f));
    }

    let _ = writeln!(h, "<h2>BRDF in the plane of incidence</h2>");
    for f in figs.iter().filter(|f| f.name.starts_with("curves")) {
        h.push_str(&figure(f));
    }
    let _ = writeln!(h, "<h2>Polar plots</h2>");
    for f in figs.iter().filter(|f| f.name.starts_with("polar")) {
        h.push_str(&figure(f));
    }
    let _ = writeln!(h, "<h2>Residuals</h2>");
    let residuals: Vec<&Figure> = figs.iter().filter(|f| f.name.starts_with("residuals")).collect();
    if residuals.is_empty() {
        let _ = writeln!(h, "<p>No joint fits, so no residual maps.</p>");
    }
    for f in residuals {
        h.push_str(&figure(f));
    }

    let _ = writeln!(h, "<h2>Colour at each geometry</h2>");
    for f in figs.iter().filter(|f| f.name == "swatches") {
        h.push_str(&figure(f));
    }

    let _ = writeln!(h, "<h2>Convergence</h2>");
    let conv: Vec<&Figure> = figs.iter().filter(|f| f.name.starts_with("convergence")).collect();
    if conv.is_empty() {
        let _ = writeln!(h, "<p>No convergence records (no fits).</p>");
    }
    for f in conv {
        h.push_str(&figure(f));
    }

    let _ = writeln!(h, "<h2>Session</h2>");
    h.push_str(&metadata(data));
    h.push_str("</body>\n</html>\n");
    h
}

fn figure(f: &Figure) -> String {
    format!(
        "<figure id=\"{0}\">{1}<figcaption>{2} (also <code>{0}.svg</code>, <code>{0}.png</code>)</figcaption></figure>\n",
        esc(&f.name),
        inline(f),
        esc(&f.title)
    )
}

fn ranking_table(data: &SessionData) -> String {
    let mut groups: Vec<&str> = data.fits.iter().map(|f| f.group.as_str()).collect();
    groups.dedup();
    let mut h = String::from(
        "<table><tr><th class=\"l\">group</th><th>#</th><th class=\"l\">model</th><th>log metric</th><th>RMS (cos)</th><th>RMS (∛)</th><th>max error</th><th>ΔE00</th><th class=\"l\">parameters</th></tr>\n",
    );
    for g in groups {
        let mut fits: Vec<_> = data.fits.iter().filter(|f| f.group == g).collect();
        fits.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
        for (i, f) in fits.iter().enumerate() {
            let ps: Vec<String> = f
                .model
                .params()
                .iter()
                .zip(&f.params)
                .enumerate()
                .map(|(i, (q, v))| {
                    let u = f.u.get(i).copied().filter(|u| u.is_finite() && *u > 0.0);
                    let from = f.u_dominant.get(i).filter(|d| !d.is_empty() && *d != "none");
                    let mut t = match (u, from) {
                        (Some(u), Some(d)) => format!("{}={v:.4}±{u:.1e} ({d})", q.name),
                        (Some(u), None) => format!("{}={v:.4}±{u:.1e}", q.name),
                        _ => format!("{}={v:.4}", q.name),
                    };
                    if f.unidentified.iter().any(|n| n == q.name) {
                        t.push_str(" ?unidentified");
                    }
                    if f.pinned.iter().any(|n| n == q.name) {
                        t.push_str(" !at-bound");
                    }
                    t
                })
                .collect();
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td class=\"l\">{}</td><td>{:.3e}</td><td>{:.3e}</td><td>{:.4}</td><td>{:.4}</td><td>{}</td><td class=\"l\">{}</td></tr>",
                esc(g),
                i + 1,
                f.model.name(),
                f.log,
                f.rms_cos,
                f.rms_cbrt,
                f.max_err,
                f.de00.map_or("–".into(), |d| format!("{d:.2}")),
                esc(&ps.join(", "))
            );
        }
    }
    h.push_str("</table>\n<p class=\"note\">± is the standard uncertainty (k = 1) from the points' noise and the measurement's systematic sources (the budget in <code>fit/summary.toml</code>), with the source that contributes most; <em>?unidentified</em>: these data cannot pin the parameter down; <em>!at-bound</em>: it sits at a bound of its range, so its value is the bound's.</p>\n");
    h
}

fn metadata(data: &SessionData) -> String {
    let m = &data.manifest;
    let mut rows: Vec<(String, String)> = vec![
        ("instrument".into(), m.instrument.clone()),
        ("link".into(), m.link.clone()),
        ("software".into(), m.software.clone()),
        ("status".into(), status_words(m)),
        ("created".into(), m.created.clone()),
        (
            "points".into(),
            format!("{} measured of {} planned", data.points.len(), m.points_planned),
        ),
    ];
    let plan = &m.config.geometry;
    for (name, set) in [
        ("plan: incidences (°)", &plan.incidence_deg),
        ("plan: views (°)", &plan.view_deg),
        ("plan: orientations (°)", &plan.orientation_deg),
    ] {
        rows.push((name.into(), set.to_string()));
    }
    for (k, v) in &data.meta {
        if [
            "white_standard",
            "dark_policy",
            "colorimetry",
            "quantity",
            "wavelengths_nm",
        ]
        .contains(&k.as_str())
        {
            rows.push((k.clone(), v.clone()));
        }
    }
    let flags: Vec<String> = data.flags.iter().map(|(f, n)| format!("{f} ×{n}")).collect();
    rows.push((
        "warnings (row flags)".into(),
        if flags.is_empty() {
            "none".into()
        } else {
            flags.join(", ")
        },
    ));
    let earlier: usize = m.runs.iter().rev().skip(1).map(|r| r.measured).sum();
    for (i, r) in m.runs.iter().enumerate() {
        let open = r.ended.is_none() && r.ended_because.is_none();
        // An open run never saved its count; the rows on disk say what it finished.
        let count = if open && i + 1 == m.runs.len() {
            data.points.len().saturating_sub(earlier)
        } else {
            r.measured
        };
        rows.push((
            format!("run {}", i + 1),
            format!(
                "started {}, {count} points, {}",
                r.started,
                r.ended_because.clone().unwrap_or_else(|| NOT_CLOSED.into())
            ),
        ));
    }
    let mut h = String::from("<table>\n");
    for (k, v) in rows {
        let _ = writeln!(
            h,
            "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
            esc(&k),
            esc(&v)
        );
    }
    h.push_str("</table>\n");
    h
}
