//! Writing a set of fits: the ranking table `gonio fit` prints, and `fit/`
//! (`summary.toml`, `ranking.csv`, `predictions.csv`, `convergence.csv`).
//!
//! Layer 4: writes files (through `session`'s error for a failed write), with what
//! `dataset` says of the input.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use super::run::Fitted;
use crate::brdf::models;
use crate::dataset::Source;
use crate::dataset::features::Features;
use crate::error::UsageError;
use crate::fit::Dataset;

/// The group a fit belongs to as tables name it: `ψ 0°`, …, or `joint`.
pub fn group(f: &Fitted) -> String {
    group_name(f.orientation)
}

/// The name of the group of fits at `orientation` (None: the joint fit).
pub fn group_name(orientation: Option<f64>) -> String {
    orientation.map_or("joint".to_string(), |o| format!("ψ {o:.0}°"))
}

/// The ranking table, best first within each group.
pub fn ranking_table(fits: &[Fitted]) -> String {
    let mut s = String::new();
    let mut groups: Vec<String> = fits.iter().map(group).collect();
    groups.dedup();
    for g in groups {
        let mut rows: Vec<&Fitted> = fits.iter().filter(|f| group(f) == g).collect();
        rows.sort_by(|a, b| crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log));
        let _ = writeln!(s, "{g}");
        let _ = writeln!(
            s,
            "  {:<3} {:<14} {:>10} {:>10} {:>9} {:>9} {:>6}  parameters ± standard uncertainty (scatter and systematics)",
            "#", "model", "log", "rms_cos", "rms_cbrt", "max_err", "ΔE00"
        );
        for (k, f) in rows.iter().enumerate() {
            let m = models::any_model(f.fit.model).ok();
            let names: Vec<&str> = m
                .map(|m| m.params().iter().map(|p| p.name).collect())
                .unwrap_or_default();
            let u: Vec<f64> = f.fit.uncertainty.iter().map(|u| u.u).collect();
            let ps: Vec<String> = names
                .iter()
                .zip(f.fit.params.iter().zip(&u))
                .map(|(n, (v, u))| {
                    let mark = if f.fit.unidentified.contains(n) { "?" } else { "" };
                    let bound = if f.fit.pinned.contains(n) { "!" } else { "" };
                    // A parameter held at a bound, or one the data cannot see, has no uncertainty to give.
                    let pm = if *u > 0.0 { format!("±{u:.1e}") } else { String::new() };
                    format!("{n}={v:.4}{pm}{mark}{bound}")
                })
                .collect();
            let dominant: Vec<String> = names
                .iter()
                .zip(&f.fit.uncertainty)
                .filter(|(_, u)| u.u > 0.0)
                .map(|(n, u)| format!("{n}:{}", u.dominant()))
                .collect();
            let de = f.de00.map_or("-".to_string(), |d| format!("{:.2}", d.0));
            let _ = writeln!(
                s,
                "  {:<3} {:<14} {:>10.3e} {:>10.3e} {:>9.4} {:>9.4} {:>6}  {}",
                k + 1,
                f.fit.model,
                f.fit.metrics.log,
                f.fit.metrics.rms_cos,
                f.fit.metrics.rms_cbrt,
                f.fit.metrics.max_err,
                de,
                ps.join(" ")
            );
            if let Some(x) = &f.fit.xyz {
                let per: Vec<String> = names
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| crate::fit::channels::ALBEDOS.contains(n))
                    .map(|(i, n)| {
                        format!(
                            "{n} X/Y/Z={:.4}/{:.4}/{:.4}",
                            x.params[0][i], x.params[1][i], x.params[2][i]
                        )
                    })
                    .collect();
                let _ = writeln!(s, "      channels {}", per.join("  "));
            }
            if !dominant.is_empty() {
                let _ = writeln!(s, "      u mostly from {}", dominant.join(" "));
            }
            let al: Vec<String> = f.albedo.iter().map(|(i, a)| format!("{i:.0}°:{a:.3}")).collect();
            let _ = writeln!(s, "      albedo (Y) {}", al.join(" "));
        }
        // A model at a bound (a needle-sharp lobe, say) has slopes the data do not
        // show; the best one with none gives the values' sensitivity.
        let free = rows.iter().find(|f| f.fit.pinned.is_empty()).or(rows.first());
        if let Some(best) = free.filter(|f| !f.fit.value_uncertainty.is_empty()) {
            let parts: Vec<String> = best
                .fit
                .value_uncertainty
                .iter()
                .filter(|(_, u)| *u > 0.0)
                .map(|(src, u)| format!("{} {:.2} %", src.name(), 100.0 * u))
                .collect();
            let total = best
                .fit
                .value_uncertainty
                .iter()
                .map(|(_, u)| u * u)
                .sum::<f64>()
                .sqrt();
            let _ = writeln!(
                s,
                "  systematic u of the measured f_r, RMS over the points ({}'s slopes for the axes and cones): {}; together {:.2} %",
                best.fit.model,
                parts.join(", "),
                100.0 * total
            );
        }
    }
    s.push_str("(u: standard uncertainty, k = 1, of the points' scatter about the fit and the budget's systematic sources; ? marks a parameter these data cannot identify: the restarts disagree, or its uncertainty exceeds a quarter of its range)\n");
    if fits.iter().any(|f| !f.fit.pinned.is_empty()) {
        s.push_str(
            "(! marks a parameter at a bound of its range: the data would take it further than the model allows)\n",
        );
    }
    s
}

/// The columns of `ranking.csv`.
const RANKING_HEADER: &str = "group,rank,model,log,rms_cos,rms_cbrt,max_err,de00_mean,de00_max,params";

/// The fits as rows of `ranking.csv`, best first within each group, groups in
/// the order they were fitted.
fn ranking_rows(fits: &[Fitted]) -> Result<Vec<String>> {
    let mut ranked: Vec<&Fitted> = fits.iter().collect();
    ranked.sort_by(|a, b| {
        let ga = fits.iter().position(|f| group(f) == group(a));
        let gb = fits.iter().position(|f| group(f) == group(b));
        ga.cmp(&gb)
            .then(crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log))
    });
    let mut rows = Vec::new();
    let mut last = String::new();
    let mut rank = 0;
    for f in &ranked {
        if group(f) != last {
            last = group(f);
            rank = 0;
        }
        rank += 1;
        let names: Vec<&str> = models::any_model(f.fit.model)?
            .params()
            .iter()
            .map(|p| p.name)
            .collect();
        let ps: Vec<String> = names
            .iter()
            .zip(&f.fit.params)
            .map(|(n, v)| format!("{n}={v}"))
            .collect();
        let m = &f.fit.metrics;
        let (de_mean, de_max) = f
            .de00
            .map_or((String::new(), String::new()), |d| (d.0.to_string(), d.1.to_string()));
        rows.push(format!(
            "{},{rank},{},{},{},{},{},{de_mean},{de_max},{}",
            group(f),
            f.fit.model,
            m.log,
            m.rms_cos,
            m.rms_cbrt,
            m.max_err,
            ps.join(";")
        ));
    }
    Ok(rows)
}

/// Several inputs' rankings in one CSV: `ranking.csv`'s columns after an `input`
/// column (quoted, as a path may hold a comma).
pub fn combined_csv(inputs: &[(String, &[Fitted])]) -> Result<String> {
    let mut s = format!("input,{RANKING_HEADER}\n");
    for (name, fits) in inputs {
        let quoted = format!("\"{}\"", name.replace('"', "\"\""));
        for row in ranking_rows(fits)? {
            let _ = writeln!(s, "{quoted},{row}");
        }
    }
    Ok(s)
}

/// Several inputs ranked together: each group's best and runner-up per input,
/// then, per model, how often it ranked first and its mean rank over all groups.
pub fn combined_table(inputs: &[(String, &[Fitted])]) -> String {
    let mut s = String::new();
    let width = inputs.iter().map(|(n, _)| n.chars().count()).max().unwrap_or(5).max(5);
    let _ = writeln!(s, "combined ranking of {} inputs", inputs.len());
    let _ = writeln!(
        s,
        "  {:<width$}  {:<7} {:<14} {:>10}  {:<14} {:>10}",
        "input", "group", "best", "log", "runner-up", "log"
    );
    // Per model: (times first, sum of ranks, groups ranked in).
    let mut tally: Vec<(&'static str, usize, usize, usize)> = Vec::new();
    for (name, fits) in inputs {
        let mut groups: Vec<String> = fits.iter().map(group).collect();
        groups.dedup();
        for g in groups {
            let mut rows: Vec<&Fitted> = fits.iter().filter(|f| group(f) == g).collect();
            rows.sort_by(|a, b| crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log));
            let cell = |k: usize| {
                rows.get(k).map_or(("-", "-".to_string()), |f| {
                    (f.fit.model, format!("{:.3e}", f.fit.metrics.log))
                })
            };
            let ((b, bl), (r, rl)) = (cell(0), cell(1));
            let _ = writeln!(s, "  {name:<width$}  {g:<7} {b:<14} {bl:>10}  {r:<14} {rl:>10}");
            for (k, f) in rows.iter().enumerate() {
                let i = match tally.iter().position(|t| t.0 == f.fit.model) {
                    Some(i) => i,
                    None => {
                        tally.push((f.fit.model, 0, 0, 0));
                        tally.len() - 1
                    }
                };
                tally[i].1 += usize::from(k == 0);
                tally[i].2 += k + 1;
                tally[i].3 += 1;
            }
        }
    }
    tally.sort_by(|a, b| (a.2 as f64 / a.3 as f64).total_cmp(&(b.2 as f64 / b.3 as f64)));
    let _ = writeln!(s, "  per model, over every input and group: first / groups, mean rank");
    for (m, first, ranks, n) in tally {
        let _ = writeln!(s, "    {m:<14} {first:>3} / {n:<3} {:>5.2}", ranks as f64 / n as f64);
    }
    s
}

#[derive(Serialize)]
struct SummaryFit<'a> {
    model: &'a str,
    group: String,
    params: toml::Table,
    spread: toml::Table,
    bootstrap_sd: toml::Table,
    /// Combined standard uncertainty of each parameter.
    u: toml::Table,
    /// The source that contributes most to it.
    u_dominant: toml::Table,
    /// Each source's contribution, per parameter.
    u_sources: toml::Table,
    /// Each source's relative RMS effect on the measured values.
    u_values: toml::Table,
    unidentified: Vec<&'a str>,
    /// Free parameters at a bound of their range.
    pinned: Vec<&'a str>,
    log: f64,
    rms_cos: f64,
    rms_cbrt: f64,
    max_err: f64,
    de00_mean: Option<f64>,
    de00_max: Option<f64>,
    params_x: Option<toml::Table>,
    params_z: Option<toml::Table>,
    stops: Vec<String>,
    evaluations: usize,
    albedo: toml::Table,
}

/// Writes `summary.toml`, `ranking.csv`, `predictions.csv` and `convergence.csv` into `dir`;
/// the summary says what the input was (`[input]`, from `source`) and what each incidence
/// shows (`[[features]]`) and with which uncertainty budget (`[budget]`).
pub fn write_results(
    dir: &Path,
    data: &Dataset,
    fits: &[Fitted],
    seed: u64,
    source: Option<&Source>,
    features: &[Features],
    budget: &crate::fit::budget::Budget,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| UsageError(format!("cannot create {}: {e}", dir.display())))?;
    let mut summary = toml::Table::new();
    summary.insert("seed".into(), toml::Value::Integer(seed as i64));
    summary.insert("samples".into(), toml::Value::Integer(data.samples.len() as i64));
    summary.insert(
        "excluded_invalid".into(),
        toml::Value::Integer(data.excluded_invalid as i64),
    );
    summary.insert(
        "excluded_grazing".into(),
        toml::Value::Integer(data.excluded_grazing as i64),
    );
    let mut list = Vec::new();
    let mut ranking = format!("{RANKING_HEADER}\n");
    for line in ranking_rows(fits)? {
        ranking.push_str(&line);
        ranking.push('\n');
    }
    // The GA's generations, then the final polish's accepted steps (mean and
    // diversity are the population's, so empty there).
    let mut conv = String::from("group,model,generation,best,mean,diversity,stage\n");
    for f in fits {
        let m = models::any_model(f.fit.model)?;
        let names: Vec<&str> = m.params().iter().map(|p| p.name).collect();
        let table = |v: &[f64]| {
            names
                .iter()
                .zip(v)
                .map(|(n, x)| (n.to_string(), toml::Value::Float(*x)))
                .collect::<toml::Table>()
        };
        let sf = SummaryFit {
            model: f.fit.model,
            group: group(f),
            params: table(&f.fit.params),
            spread: table(&f.fit.spread),
            bootstrap_sd: table(&f.fit.bootstrap_sd),
            u: table(&f.fit.uncertainty.iter().map(|u| u.u).collect::<Vec<_>>()),
            u_dominant: names
                .iter()
                .zip(&f.fit.uncertainty)
                .map(|(n, u)| (n.to_string(), toml::Value::String(u.dominant().into())))
                .collect(),
            u_sources: names
                .iter()
                .zip(&f.fit.uncertainty)
                .map(|(n, u)| {
                    let mut t: toml::Table = u
                        .sources
                        .iter()
                        .map(|(s, v)| (s.name().to_string(), toml::Value::Float(*v)))
                        .collect();
                    t.insert("scatter".into(), toml::Value::Float(u.scatter));
                    (n.to_string(), toml::Value::Table(t))
                })
                .collect(),
            u_values: f
                .fit
                .value_uncertainty
                .iter()
                .map(|(s, u)| (s.name().to_string(), toml::Value::Float(*u)))
                .collect(),
            unidentified: f.fit.unidentified.clone(),
            pinned: f.fit.pinned.clone(),
            log: f.fit.metrics.log,
            rms_cos: f.fit.metrics.rms_cos,
            rms_cbrt: f.fit.metrics.rms_cbrt,
            max_err: f.fit.metrics.max_err,
            de00_mean: f.de00.map(|d| d.0),
            de00_max: f.de00.map(|d| d.1),
            params_x: f.fit.xyz.as_ref().map(|x| table(&x.params[0])),
            params_z: f.fit.xyz.as_ref().map(|x| table(&x.params[2])),
            stops: f.fit.runs.iter().map(|r| r.stop.word().to_string()).collect(),
            evaluations: f.fit.evaluations,
            albedo: f
                .albedo
                .iter()
                .map(|(i, a)| (format!("{i:.0}"), toml::Value::Float(*a)))
                .collect(),
        };
        list.push(toml::Value::try_from(sf)?);
        for g in &f.fit.convergence {
            let _ = writeln!(
                conv,
                "{},{},{},{},{},{},ga",
                group(f),
                f.fit.model,
                g.n,
                g.best,
                g.mean,
                g.diversity
            );
        }
        let after = f.fit.convergence.len();
        for (k, c) in f.fit.polish.iter().enumerate() {
            let _ = writeln!(conv, "{},{},{},{c},,,polish", group(f), f.fit.model, after + k);
        }
    }
    if let Some(source) = source {
        summary.insert("input".into(), toml::Value::try_from(source)?);
    }
    summary.insert("budget".into(), toml::Value::try_from(budget)?);
    if !features.is_empty() {
        summary.insert("features".into(), toml::Value::try_from(features)?);
    }
    summary.insert("fits".into(), toml::Value::Array(list));
    let joint: Vec<&Fitted> = fits.iter().filter(|f| f.orientation.is_none()).collect();
    let shown: Vec<&Fitted> = if joint.is_empty() { fits.iter().collect() } else { joint };
    let write = |name: &str, text: &str| -> Result<()> {
        let p = dir.join(name);
        Ok(std::fs::write(&p, text).map_err(crate::session::io_err(&p))?)
    };
    write("summary.toml", &toml::to_string(&summary)?)?;
    write("ranking.csv", &ranking)?;
    write_predictions(&dir.join("predictions.csv"), data, &shown, budget)?;
    write("convergence.csv", &conv)?;
    Ok(())
}

/// Samples per block of `predictions.csv`, formatted side by side and written in order.
const PREDICTION_BLOCK: usize = 4096;

/// Writes `predictions.csv`: each sample's geometry, its measured f_r, each
/// fit of `shown` at it (NaN outside the fit's orientation) and its systematic
/// standard uncertainty (see [`systematic_u`]). Streamed block by block, so a
/// data set of any size costs a few blocks of memory.
fn write_predictions(
    path: &Path,
    data: &Dataset,
    shown: &[&Fitted],
    budget: &crate::fit::budget::Budget,
) -> Result<()> {
    use rayon::prelude::*;
    use std::io::Write as _;
    let io = |e: std::io::Error| crate::session::io_err(path)(e);
    let file = std::fs::File::create(path).map_err(&io)?;
    let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
    let mut header = String::from("theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,orientation_deg,measured");
    for f in shown {
        let _ = write!(header, ",{}@{}", f.fit.model, group(f).replace(' ', ""));
    }
    header.push_str(",u_sys_measured\n");
    out.write_all(header.as_bytes()).map_err(&io)?;
    let ms: Vec<&dyn models::Model> = shown
        .iter()
        .map(|f| models::any_model(f.fit.model))
        .collect::<Result<_, _>>()?;
    let ranked = uncertainty_order(shown);
    let block = |part: &[crate::fit::Sample]| {
        let u = systematic_u(part, shown, &ms, &ranked, budget);
        let mut text: Vec<u8> = Vec::with_capacity(part.len() * 120);
        // ryu: the shortest text that reads back as the same number, several times
        // faster than `{}`; angles to 0.1 millidegree, as the sweep records them.
        let mut digits = ryu::Buffer::new();
        let mut put = |text: &mut Vec<u8>, x: f64| text.extend_from_slice(digits.format(x).as_bytes());
        for (s, u) in part.iter().zip(&u) {
            let (ti, pi) = s.l.to_polar_deg();
            let (to, po) = s.v.to_polar_deg();
            for x in [ti, pi, to, po] {
                push_angle(&mut text, x);
                text.push(b',');
            }
            put(&mut text, s.orientation);
            text.push(b',');
            put(&mut text, s.y);
            for (f, m) in shown.iter().zip(&ms) {
                let v = if f.orientation.is_none_or(|o| o == s.orientation) {
                    m.eval(&f.fit.params, s.l, s.v)
                } else {
                    f64::NAN
                };
                text.push(b',');
                put(&mut text, v);
            }
            text.push(b',');
            put(&mut text, *u);
            text.push(b'\n');
        }
        text
    };
    // A few blocks per core at a time, formatted side by side and written in
    // order by a thread of their own, so the next blocks are formatted while
    // the last are written.
    let (send, receive) = std::sync::mpsc::sync_channel::<Vec<Vec<u8>>>(1);
    std::thread::scope(|scope| {
        let writer = scope.spawn(move || -> std::io::Result<()> {
            for texts in receive {
                for t in &texts {
                    out.write_all(t)?;
                }
            }
            out.flush()
        });
        for batch in data.samples.chunks(PREDICTION_BLOCK * 16) {
            let texts: Vec<Vec<u8>> = batch.par_chunks(PREDICTION_BLOCK).map(block).collect();
            if send.send(texts).is_err() {
                // The writer stopped on an error, which it returns.
                break;
            }
        }
        drop(send);
        match writer.join() {
            Ok(written) => written.map_err(&io),
            // A panic in the writer is the writer's: passed on as it was.
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })?;
    Ok(())
}

/// Appends `x` rounded to 0.1 millidegree, as the sweep records angles, in the
/// text ryu gives that rounded value (the shortest that reads back as it:
/// `54.7563`, `5.0`, `-0.0`), written from its integer count of 0.1
/// millidegrees, which takes a fraction of ryu's time; half of a large
/// `predictions.csv`'s numbers are angles.
fn push_angle(text: &mut Vec<u8>, x: f64) {
    let k = (x * 1e4).round();
    if k.is_nan() || k.abs() >= 1e15 {
        text.extend_from_slice(ryu::Buffer::new().format(k / 1e4).as_bytes());
        return;
    }
    if (k / 1e4).is_sign_negative() {
        text.push(b'-');
    }
    let k = k.abs() as u64;
    let (whole, frac) = (k / 10_000, k % 10_000);
    text.extend_from_slice(itoa::Buffer::new().format(whole).as_bytes());
    text.push(b'.');
    if frac == 0 {
        text.push(b'0');
        return;
    }
    let places = [
        b'0' + (frac / 1000) as u8,
        b'0' + (frac / 100 % 10) as u8,
        b'0' + (frac / 10 % 10) as u8,
        b'0' + (frac % 10) as u8,
    ];
    let mut len = 4;
    while places[len - 1] == b'0' {
        len -= 1;
    }
    text.extend_from_slice(&places[..len]);
}

/// Indices into `shown`, best first: the order in which fits give a sample's
/// systematic uncertainty (a fit with a parameter at a bound counts as worse
/// than any without, as in `ranking_table`).
fn uncertainty_order(shown: &[&Fitted]) -> Vec<usize> {
    let mut ranked: Vec<usize> = (0..shown.len()).collect();
    ranked.sort_by(|a, b| {
        let (a, b) = (&shown[*a].fit, &shown[*b].fit);
        (!a.pinned.is_empty())
            .cmp(&!b.pinned.is_empty())
            .then(crate::fit::ga::order(a.metrics.log, b.metrics.log))
    });
    ranked
}

/// The systematic standard uncertainty of each measured value of `samples`,
/// all of the budget's sources together, with the slopes of the first fit of
/// `ranked` (indices into `shown`, models `ms`) that covers its orientation
/// (NaN where none covers it).
fn systematic_u(
    samples: &[crate::fit::Sample],
    shown: &[&Fitted],
    ms: &[&dyn models::Model],
    ranked: &[usize],
    budget: &crate::fit::budget::Budget,
) -> Vec<f64> {
    let mut u = vec![f64::NAN; samples.len()];
    let mut done = vec![false; samples.len()];
    for &k in ranked {
        let f = shown[k];
        let idx: Vec<usize> = (0..samples.len())
            .filter(|i| !done[*i] && f.orientation.is_none_or(|o| o == samples[*i].orientation))
            .collect();
        if idx.is_empty() {
            continue;
        }
        let part: Vec<crate::fit::Sample> = idx.iter().map(|i| samples[*i]).collect();
        let ctx = crate::fit::budget::Context::new(ms[k], &f.fit.params, &part, budget);
        let per = crate::fit::uncertainty::value_uncertainty(ms[k], &f.fit.params, &part, &ctx);
        for (j, i) in idx.iter().enumerate() {
            u[*i] = per.iter().map(|(_, v)| v[j] * v[j]).sum::<f64>().sqrt();
            done[*i] = true;
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn an_angle_is_written_as_ryu_writes_it_rounded_to_a_tenth_of_a_millidegree() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut values: Vec<f64> = (0..200_000).map(|_| rng.random_range(-360.0..360.0)).collect();
        values.extend((0..20_000).map(|_| rng.random_range(-0.01..0.01)));
        values.extend([
            0.0,
            -0.0,
            -0.00004,
            0.00005,
            1e-4,
            5.0,
            90.0,
            -180.0,
            359.99995,
            12.3,
            1e12,
            f64::NAN,
        ]);
        for x in values {
            let mut text = Vec::new();
            push_angle(&mut text, x);
            let text = String::from_utf8(text).unwrap();
            let want = ryu::Buffer::new().format((x * 1e4).round() / 1e4).to_string();
            assert_eq!(text, want, "{x}");
        }
    }
}
