//! `gonio eval`: a model's f_r at the geometries of a CSV file, to check it against another implementation.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use super::UsageError;
use crate::brdf::models::{self, Model};
use crate::domain::Interval;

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

/// `gonio eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    if args.model.eq_ignore_ascii_case("list") {
        for m in models::MODELS.iter() {
            let ps: Vec<String> = m
                .params()
                .iter()
                .map(|p| format!("{} [{}, {}]{}", p.name, p.lo, p.hi, if p.log { " log" } else { "" }))
                .collect();
            println!("{:<14} {}", m.name(), ps.join(", "));
        }
        return Ok(());
    }
    let m = models::model(&args.model).map_err(|e| UsageError(e.to_string()))?;
    let p = parameters(m, &args.params)?;
    let Some(path) = args.geometry else {
        bail!(UsageError(
            "--geometry FILE.csv is needed (columns theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg)".into()
        ));
    };
    let text = std::fs::read_to_string(&path).map_err(|e| UsageError(format!("{}: {e}", path.display())))?;
    let csv = super::table::Csv::parse(&path, &text)?;
    let [a, b, c, d] = csv.geometry()?;
    println!("{},f_r", csv.header);
    for &(n, line) in &csv.rows {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| csv.number(n, &f, i);
        let g = [num(a)?, num(b)?, num(c)?, num(d)?];
        println!("{line},{}", models::eval_deg(m, &p, g));
    }
    Ok(())
}
