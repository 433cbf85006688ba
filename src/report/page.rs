//! The report page: well-formed XHTML (so any XML parser reads it), every figure
//! inline, the preview as an embedded PNG, and nothing fetched from anywhere.

use std::fmt::Write as _;

use base64::Engine as _;

use super::data::{FitRecord, SessionData};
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

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1240px;color:#222;padding:0 1em}\
h1{font-weight:500}h2{font-weight:500;border-bottom:1px solid #ccc;margin-top:2em}\
table{border-collapse:collapse;font-size:0.9em}td,th{padding:2px 8px;border-bottom:1px solid #eee;text-align:right;vertical-align:top}\
td.l,th.l{text-align:left}td:not(.l){white-space:nowrap}.note{background:#fff6e0;padding:0.6em 1em;border-left:4px solid #e6a000}\
.summary{background:#f4f7fb;border:1px solid #c9d6e6;padding:0.8em 1.2em;border-radius:4px}.summary h2{margin-top:0.2em;border:none}\
nav ol{columns:2;font-size:0.95em}\
[role=tablist]{display:flex;flex-wrap:wrap;gap:4px;margin:0.6em 0}\
[role=tab]{font:inherit;padding:4px 12px;border:1px solid #aab;background:#f3f3f6;border-radius:4px 4px 0 0;cursor:pointer}\
[role=tab][aria-selected=true]{background:#fff;border-bottom-color:#fff;font-weight:600}\
[hidden]{display:none}\
figure{margin:1em 0}figcaption{color:#555;font-size:0.9em}svg{max-width:100%;height:auto}";

/// Switches the panels of each tab list: the only script on the page, inline.
const SCRIPT: &str = "document.querySelectorAll('[role=tablist]').forEach(function(list){\
var tabs=list.querySelectorAll('[role=tab]');\
tabs.forEach(function(t){t.addEventListener('click',function(){\
tabs.forEach(function(u){var on=u===t;u.setAttribute('aria-selected',on?'true':'false');\
var p=document.getElementById(u.getAttribute('aria-controls'));\
if(on){p.removeAttribute('hidden');}else{p.setAttribute('hidden','hidden');}});});});});";

/// The sections of the page, in order: (id, heading).
const SECTIONS: [(&str, &str); 12] = [
    ("summary", "Summary"),
    ("preview", "Preview"),
    ("ranking", "Model ranking"),
    ("curves", "BRDF in the plane of incidence"),
    ("polar", "Polar plots"),
    ("orientations", "Parameters against the orientation"),
    ("views", "The fit over the hemisphere"),
    ("residuals", "Residuals"),
    ("colour", "Colour at each geometry"),
    ("colour-science", "Colour science"),
    ("convergence", "Convergence"),
    ("session", "Session"),
];

fn heading(id: &str) -> String {
    let title = SECTIONS.iter().find(|s| s.0 == id).map_or(id, |s| s.1);
    format!("<h2 id=\"{id}\">{}</h2>\n", esc(title))
}

/// Tabs over `panels` (label, figures), the first shown; `id` names the group.
pub fn tabs(id: &str, label: &str, panels: &[(String, Vec<&Figure>)]) -> String {
    let mut h = format!("<div role=\"tablist\" aria-label=\"{}\">", esc(label));
    for (i, (name, _)) in panels.iter().enumerate() {
        let _ = write!(
            h,
            "<button type=\"button\" role=\"tab\" id=\"tab-{id}-{i}\" aria-controls=\"panel-{id}-{i}\" aria-selected=\"{}\">{}</button>",
            i == 0,
            esc(name)
        );
    }
    h.push_str("</div>\n");
    for (i, (_, figs)) in panels.iter().enumerate() {
        let hidden = if i == 0 { "" } else { " hidden=\"hidden\"" };
        let _ = writeln!(
            h,
            "<div role=\"tabpanel\" id=\"panel-{id}-{i}\" aria-labelledby=\"tab-{id}-{i}\"{hidden}>"
        );
        for f in figs {
            h.push_str(&figure(f));
        }
        h.push_str("</div>\n");
    }
    h
}

/// The notes the reader should see first: what is missing or incomplete.
fn notes(data: &SessionData) -> Vec<String> {
    let m = &data.manifest;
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
    if !data.flags.is_empty() {
        let flags: Vec<String> = data.flags.iter().map(|(f, n)| format!("{} ×{n}", esc(f))).collect();
        notes.push(format!(
            "Rows carry flags: {} (outlined in the residual and colour maps).",
            flags.join(", ")
        ));
    }
    notes
}

/// What the data are, in a sentence.
fn provenance(data: &SessionData) -> String {
    let m = &data.manifest;
    match data.simulated() {
        Some(sim) if sim.truth.is_some() => format!(
            "<strong>Simulated</strong>: {} with the sample model <code>{}</code>, which is itself one of the fitted models, with known parameters: the table below sets the fit against the truth.",
            esc(&m.instrument),
            esc(&sim.sample)
        ),
        Some(sim) if sim.fabric => format!(
            "<strong>Simulated</strong>: {} with the sample model <code>{}</code>, the woven-cloth model of <code>docs/cloth.md</code>. None of the fitted models is that model, so the fits approximate it and no truth exists for their parameters.",
            esc(&m.instrument),
            esc(&sim.sample)
        ),
        Some(sim) => format!(
            "<strong>Simulated</strong>: {} with the sample model <code>{}</code>.",
            esc(&m.instrument),
            esc(&sim.sample)
        ),
        None => format!(
            "<strong>Measured</strong> on {} ({}).",
            esc(&m.instrument),
            esc(&m.link)
        ),
    }
}

/// The fit channel, and what ΔE00 means in it.
fn channel_words(data: &SessionData) -> String {
    if data.fits.iter().any(|f| f.xyz) {
        "X, Y and Z: the models share one lobe and each channel has its own albedo, so ΔE00 compares the full colour of model and data.".into()
    } else {
        "Y (luminance factor) alone: each model predicts Y and borrows the measured chromaticity, so ΔE00 here measures differences of lightness only. Fit with <code>--channel XYZ</code> for a colour comparison.".into()
    }
}

/// `name=value±u` for each parameter of `f`, with `?` and `!` flags.
fn param_texts(f: &FitRecord) -> Vec<String> {
    f.model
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
        .collect()
}

fn summary(data: &SessionData) -> String {
    let m = &data.manifest;
    let mut h = String::from("<section class=\"summary\">\n");
    h.push_str(&heading("summary"));
    let degrees = |v: Vec<f64>| {
        v.iter()
            .map(|x| format!("{:.0}°", x + 0.0))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut rows: Vec<(String, String)> = vec![
        ("data".into(), provenance(data)),
        (
            "sample".into(),
            format!(
                "{}{}",
                esc(&m.config.sample.name),
                if m.config.sample.description.is_empty() {
                    String::new()
                } else {
                    format!(" — {}", esc(&m.config.sample.description))
                }
            ),
        ),
        (
            "points".into(),
            format!(
                "{} of {} planned; orientations ψ {}; incidences θi {}",
                data.points.len(),
                m.points_planned,
                degrees(data.orientations()),
                degrees(data.incidences())
            ),
        ),
    ];
    if let Some(a) = &data.adaptive {
        let by: Vec<String> = a.by_reason.iter().map(|(r, n)| format!("{n} {r}")).collect();
        rows.push((
            "adaptive".into(),
            format!(
                "chosen as the sweep went: a coarse pass, then {} round{} ({}){}; why each point was chosen is in adaptive.csv",
                a.rounds,
                if a.rounds == 1 { "" } else { "s" },
                by.join(", "),
                a.stopped.as_ref().map_or(String::new(), |w| format!("; stopped because {}", esc(w)))
            ),
        ));
    }
    if !data.fits.is_empty() {
        rows.push(("fit channel".into(), channel_words(data)));
    }
    let mut groups: Vec<&str> = data.fits.iter().map(|f| f.group.as_str()).collect();
    groups.dedup();
    for g in groups {
        let best = data
            .fits
            .iter()
            .filter(|f| f.group == g)
            .min_by(|a, b| crate::fit::ga::order(a.log, b.log));
        if let Some(f) = best {
            rows.push((
                format!("best fit, {g}"),
                format!(
                    "<strong>{}</strong>: log metric {:.3e}, RMS (cos) {:.3e} 1/sr, ΔE00 {}; {}",
                    f.model.name(),
                    f.log,
                    f.rms_cos,
                    f.de00.map_or("–".into(), |d| format!("{d:.2}")),
                    esc(&param_texts(f).join(", "))
                ),
            ));
        }
    }
    let notes = notes(data);
    rows.push((
        "warnings".into(),
        if notes.is_empty() {
            "none".into()
        } else {
            notes.join("<br/>")
        },
    ));
    h.push_str("<table>\n");
    for (k, v) in rows {
        let _ = writeln!(h, "<tr><th class=\"l\">{}</th><td class=\"l\">{v}</td></tr>", esc(&k));
    }
    h.push_str("</table>\n");
    h.push_str(&truth_table(data));
    h.push_str("</section>\n");
    h
}

/// True against fitted parameters, when the simulated sample is the fitted silk-ward.
fn truth_table(data: &SessionData) -> String {
    let Some(truth) = data.simulated().and_then(|s| s.truth) else {
        return String::new();
    };
    let Some(f) = data.joint().into_iter().find(|f| f.model.name() == "silk-ward") else {
        return String::new();
    };
    let mut h = String::from(
        "<p>The joint <code>silk-ward</code> fit against the simulated sample's parameters (ρd: the Y-weighted mean of its spectrum):</p>\n<table><tr><th class=\"l\">parameter</th><th>true</th><th>fitted</th><th>u (k = 1)</th><th>(fitted − true)/u</th></tr>\n",
    );
    for (i, q) in f.model.params().iter().enumerate() {
        let (t, v, u) = (truth[i], f.params[i], f.u.get(i).copied().unwrap_or(f64::NAN));
        let z = if u.is_finite() && u > 0.0 {
            format!("{:+.1}", (v - t) / u)
        } else {
            "–".into()
        };
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td>{t:.4}</td><td>{v:.4}</td><td>{u:.1e}</td><td>{z}</td></tr>",
            q.name
        );
    }
    h.push_str("</table>\n");
    h
}

/// The whole page.
pub fn html(data: &SessionData, figs: &[Figure], renders: &[(String, Vec<u8>)]) -> String {
    let m = &data.manifest;
    let mut h = String::new();
    let _ = write!(
        h,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!DOCTYPE html>\n<html xmlns=\"http://www.w3.org/1999/xhtml\" lang=\"en\">\n<head><meta charset=\"UTF-8\"/><title>gonio report: {}</title><style>{STYLE}</style></head>\n<body>\n",
        esc(&m.config.sample.name)
    );
    let _ = writeln!(
        h,
        "<h1>{} — goniospectrophotometric session ({})</h1>",
        esc(&m.config.sample.name),
        data.word()
    );
    h.push_str(&summary(data));
    h.push_str("<nav><h2>Contents</h2><ol>");
    for (id, title) in SECTIONS.iter().skip(1) {
        let _ = write!(h, "<li><a href=\"#{id}\">{}</a></li>", esc(title));
    }
    h.push_str("</ol></nav>\n");

    h.push_str(&heading("preview"));
    for (caption, png) in renders {
        let b64 = base64::engine::general_purpose::STANDARD.encode(png);
        let _ = writeln!(
            h,
            "<figure><img alt=\"rendered cloth\" src=\"data:image/png;base64,{b64}\"/><figcaption>{}</figcaption></figure>",
            esc(caption)
        );
    }

    let named = |prefix: &str| -> Vec<&Figure> { figs.iter().filter(|f| f.name.starts_with(prefix)).collect() };
    // Exact names: a prefix would take polar-inc50 for polar-inc5.
    let exact = |names: &[String]| -> Vec<&Figure> { figs.iter().filter(|f| names.contains(&f.name)).collect() };
    h.push_str(&heading("ranking"));
    if data.fits.is_empty() {
        let _ = writeln!(h, "<p>No fits.</p>");
    } else {
        h.push_str(&ranking_table(data));
        let mut groups: Vec<&str> = data.fits.iter().map(|f| f.group.as_str()).collect();
        groups.dedup();
        let panels: Vec<(String, Vec<&Figure>)> = groups
            .iter()
            .map(|g| {
                let slug = super::slug(g);
                let mine = figs
                    .iter()
                    .filter(|f| f.name == format!("ranking-{slug}") || f.name == format!("metrics-{slug}"))
                    .collect();
                (g.to_string(), mine)
            })
            .collect();
        h.push_str(&tabs("ranking", "fit group", &panels));
    }

    h.push_str(&heading("curves"));
    let panels: Vec<(String, Vec<&Figure>)> = data
        .orientations()
        .iter()
        .map(|o| {
            (
                format!("ψ {o:.0}°"),
                exact(&[format!("curves-psi{o:.0}-linear"), format!("curves-psi{o:.0}-log")]),
            )
        })
        .collect();
    h.push_str(&tabs("curves", "orientation", &panels));

    h.push_str(&heading("polar"));
    let panels: Vec<(String, Vec<&Figure>)> = data
        .incidences()
        .iter()
        .map(|i| {
            (
                format!("θi {:.0}°", i + 0.0),
                exact(&[format!("polar-inc{:.0}", i + 0.0)]),
            )
        })
        .collect();
    h.push_str(&tabs("polar", "incidence", &panels));

    h.push_str(&heading("orientations"));
    let per = named("params-psi-");
    if per.is_empty() {
        let _ = writeln!(
            h,
            "<p>No model was fitted per orientation at more than one ψ (<code>gonio fit --mode both</code> fits each orientation alone).</p>"
        );
    } else {
        let panels: Vec<(String, Vec<&Figure>)> = per
            .iter()
            .map(|f| (f.name.trim_start_matches("params-psi-").to_string(), vec![*f]))
            .collect();
        h.push_str(&tabs("orientations", "model", &panels));
    }

    h.push_str(&heading("views"));
    let views: Vec<(String, Vec<&Figure>)> = data
        .incidences()
        .iter()
        .map(|i| {
            let mine = figs
                .iter()
                .filter(|f| {
                    f.name == format!("hemisphere-inc{:.0}", i + 0.0) || f.name == format!("lobe-inc{:.0}", i + 0.0)
                })
                .collect();
            (format!("θi {:.0}°", i + 0.0), mine)
        })
        .filter(|p: &(String, Vec<&Figure>)| !p.1.is_empty())
        .collect();
    if views.is_empty() {
        let _ = writeln!(h, "<p>No joint fits, so no views of one.</p>");
    } else {
        let _ = writeln!(
            h,
            "<p>The hemispherical maps mark every geometry the sweep measured: the fit is judged by data only along those lines; everywhere else it is the model's extrapolation.</p>"
        );
        h.push_str(&tabs("views", "incidence", &views));
        for f in figs.iter().filter(|f| f.name == "slice-joint") {
            h.push_str(&figure(f));
        }
    }

    h.push_str(&heading("residuals"));
    let residuals = named("residuals-");
    if residuals.is_empty() {
        let _ = writeln!(h, "<p>No joint fits, so no residual maps.</p>");
    } else {
        let panels: Vec<(String, Vec<&Figure>)> = residuals
            .iter()
            .map(|f| (f.name.trim_start_matches("residuals-").to_string(), vec![*f]))
            .collect();
        h.push_str(&tabs("residuals", "model", &panels));
    }

    h.push_str(&heading("colour"));
    for f in figs.iter().filter(|f| f.name == "swatches") {
        h.push_str(&figure(f));
    }

    h.push_str(&heading("colour-science"));
    if !data.fits.is_empty() {
        let _ = writeln!(h, "<p>Fit channel: {}</p>", channel_words(data));
    }
    let spectra: Vec<(String, Vec<&Figure>)> = data
        .incidences()
        .iter()
        .map(|i| {
            (
                format!("β(λ), θi {:.0}°", i + 0.0),
                exact(&[format!("spectra-inc{:.0}", i + 0.0)]),
            )
        })
        .collect();
    h.push_str(&tabs("spectra", "incidence", &spectra));
    let gonio: Vec<(String, Vec<&Figure>)> = data
        .orientations()
        .iter()
        .map(|o| (format!("CIELAB, ψ {o:.0}°"), exact(&[format!("goniocolour-psi{o:.0}")])))
        .collect();
    h.push_str(&tabs("goniocolour", "orientation", &gonio));
    for f in figs
        .iter()
        .filter(|f| f.name == "de00-orientations" || f.name == "albedo-joint")
    {
        h.push_str(&figure(f));
    }

    h.push_str(&heading("convergence"));
    let conv = named("convergence-");
    if conv.is_empty() {
        let _ = writeln!(h, "<p>No convergence records (no fits).</p>");
    } else {
        let panels: Vec<(String, Vec<&Figure>)> = conv
            .iter()
            .map(|f| {
                let slug = f.name.trim_start_matches("convergence-");
                // The group as the rest of the page names it (ψ 0°, joint).
                let group = data
                    .fits
                    .iter()
                    .map(|g| g.group.as_str())
                    .find(|g| super::slug(g) == slug)
                    .unwrap_or(slug);
                (group.to_string(), vec![*f])
            })
            .collect();
        h.push_str(&tabs("convergence", "fit group", &panels));
    }

    h.push_str(&heading("session"));
    h.push_str(&metadata(data));
    let _ = writeln!(h, "<script>//<![CDATA[\n{SCRIPT}\n//]]></script>");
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
    // In a Y fit ΔE00 compares lightness alone (the model borrows the measured chromaticity).
    let de = if data.fits.iter().any(|f| f.xyz) {
        ""
    } else {
        " (L* only)"
    };
    let mut h = format!(
        "<table><tr><th class=\"l\">group</th><th>#</th><th class=\"l\">model</th><th>log metric</th><th>RMS (cos, 1/sr)</th><th>RMS (∛)</th><th>max error (1/sr)</th><th>ΔE00{de}</th><th class=\"l\">parameters</th></tr>\n",
    );
    for g in groups {
        let mut fits: Vec<_> = data.fits.iter().filter(|f| f.group == g).collect();
        fits.sort_by(|a, b| crate::fit::ga::order(a.log, b.log));
        for (i, f) in fits.iter().enumerate() {
            let ps = param_texts(f);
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
    h.push_str("</table>\n<p class=\"note\">± is the standard uncertainty (k = 1) from the points' noise and the measurement's systematic sources (the budget in <code>fit/summary.toml</code>), with the source that contributes most; <em>?unidentified</em>: these data cannot pin the parameter down; <em>!at-bound</em>: it sits at a bound of its range, so its value is the bound's. ΔE00: the mean CIEDE2000 difference between model and data colours under the session's colorimetry; in a Y fit the model borrows the measured chromaticity, so it measures lightness only.</p>\n");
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
