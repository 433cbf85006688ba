//! `gonio eval`: a model's f_r at the geometries of a CSV file, to check it against another implementation.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use super::UsageError;
use crate::brdf::cloth::{Fabric, PRESETS};
use crate::brdf::models::{self, Model};
use crate::domain::Interval;
use crate::units::Vec3;

/// Options of `gonio eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model name (`gonio eval --model list` lists them).
    #[arg(long)]
    pub model: String,
    /// Every parameter once, as `name=value,name=value,...`, each within the model's bounds.
    #[arg(long, default_value = "")]
    pub params: String,
    /// CSV with columns theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg (others are kept).
    #[arg(long)]
    pub geometry: Option<PathBuf>,
}

fn parameters(m: &dyn Model, text: &str) -> Result<Vec<f64>> {
    let names: Vec<&str> = m.params().iter().map(|p| p.name).collect();
    let mut values = vec![None; names.len()];
    for kv in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let Some((k, v)) = kv.split_once('=') else {
            bail!(UsageError(format!("--params: {kv:?} is not name=value")));
        };
        let i = names.iter().position(|n| *n == k.trim()).ok_or_else(|| {
            UsageError(format!(
                "{} has no parameter {k:?}; its parameters are {}",
                m.name(),
                names.join(", ")
            ))
        })?;
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| UsageError(format!("--params: {k} = {v:?} is not a number")))?;
        // The model's bounds: outside them a formula gives NaN (α = 0) or nonsense (ρd = −1).
        let p = &m.params()[i];
        if !Interval::closed(p.lo, p.hi).contains(x) {
            bail!(UsageError(format!(
                "--params: {k} = {x} is outside {}'s bounds [{}, {}]",
                m.name(),
                p.lo,
                p.hi
            )));
        }
        if values[i].replace(x).is_some() {
            bail!(UsageError(format!("--params: {k} is given twice")));
        }
    }
    let missing: Vec<&str> = names
        .iter()
        .zip(&values)
        .filter(|(_, v)| v.is_none())
        .map(|(n, _)| *n)
        .collect();
    if !missing.is_empty() {
        bail!(UsageError(format!(
            "{} needs {}; missing: {}",
            m.name(),
            names.join(", "),
            missing.join(", ")
        )));
    }
    Ok(values.into_iter().flatten().collect())
}

/// The `sadeghi` fabric of `--params preset=NAME,phi0_deg=X` (`preset` is the
/// one text-valued parameter: a fabric of `docs/cloth.md` §3, monochrome).
fn fabric(text: &str) -> Result<Fabric> {
    let (mut preset, mut phi0) = (None, None);
    for kv in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let Some((k, v)) = kv.split_once('=') else {
            bail!(UsageError(format!("--params: {kv:?} is not name=value")));
        };
        let (k, v) = (k.trim(), v.trim());
        let slot_taken = match k {
            "preset" => preset.replace(v.to_string()).is_some(),
            "phi0_deg" => {
                let x: f64 = v
                    .parse()
                    .map_err(|_| UsageError(format!("--params: phi0_deg = {v:?} is not a number")))?;
                if !Interval::closed(-90.0, 90.0).contains(x) {
                    bail!(UsageError(format!("--params: phi0_deg = {x} is outside [-90, 90]")));
                }
                phi0.replace(x).is_some()
            }
            _ => bail!(UsageError(format!(
                "sadeghi has no parameter {k:?}; its parameters are preset, phi0_deg"
            ))),
        };
        if slot_taken {
            bail!(UsageError(format!("--params: {k} is given twice")));
        }
    }
    let (Some(name), Some(phi0_deg)) = (preset, phi0) else {
        bail!(UsageError("sadeghi needs preset=NAME and phi0_deg=X".into()));
    };
    let mut f = Fabric::preset(&name).ok_or_else(|| {
        UsageError(format!(
            "--params: preset {name:?} is not a fabric; the fabrics are {}",
            PRESETS.join(", ")
        ))
    })?;
    f.phi0_deg = phi0_deg;
    Ok(f)
}

/// `gonio eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    if args.model.eq_ignore_ascii_case("list") {
        for m in models::MODELS.iter().chain(models::CLOTH_MODELS.iter()) {
            let ps: Vec<String> = m
                .params()
                .iter()
                .map(|p| format!("{} [{}, {}]{}", p.name, p.lo, p.hi, if p.log { " log" } else { "" }))
                .collect();
            outln!("{:<14} {}", m.name(), ps.join(", "));
        }
        outln!("{:<14} preset [{}], phi0_deg [-90, 90]", "sadeghi", PRESETS.join(" | "));
        return Ok(());
    }
    let fr: Box<dyn Fn([f64; 4]) -> f64> = if args.model.eq_ignore_ascii_case("sadeghi") {
        let f = fabric(&args.params)?.sampled();
        Box::new(move |g| f.eval(Vec3::from_polar_deg(g[0], g[1]), Vec3::from_polar_deg(g[2], g[3])))
    } else {
        let m = models::any_model(&args.model).map_err(|e| UsageError(format!("{e}, sadeghi")))?;
        let p = parameters(m, &args.params)?;
        Box::new(move |g| models::eval_deg(m, &p, g))
    };
    let Some(path) = args.geometry else {
        bail!(UsageError(
            "--geometry FILE.csv is needed (columns theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg)".into()
        ));
    };
    let text = super::read_input(&path)?;
    let csv = crate::dataset::table::Csv::parse(&path, &text)?;
    let [a, b, c, d] = csv.geometry()?;
    // Every row is read before any is printed: a bad row gives an error, not half a table.
    let mut out = format!("{},f_r\n", csv.header);
    for &(n, line) in &csv.rows {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| csv.number(n, &f, i);
        let g = [num(a)?, num(b)?, num(c)?, num(d)?];
        out.push_str(&format!("{line},{}\n", fr(g)));
    }
    out!("{out}");
    Ok(())
}
