//! `gonio fit`: its options, and the command: read the input ([`crate::dataset`]), fit
//! ([`crate::fit::run`]), write `fit/` and print the ranking ([`crate::fit::results`]).

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::builder::PossibleValue;
use clap::{Args, ValueEnum};
use rayon::prelude::*;

use super::UsageError;
use crate::dataset::Input;
use crate::dataset::features::{Features, features};
use crate::domain::{AGE_S, Interval};
use crate::fit::ga;
use crate::fit::results::{combined_csv, combined_table, group_name, ranking_table, write_results};
use crate::fit::run::{Fitted, Progress, chosen, fit_all_observed};
use crate::fit::{Channel, Crossover, FitConfig, Selection};

// Where callers of the command line's module found them before they moved to the library.
pub use crate::dataset::read_dataset;
pub use crate::fit::run::Mode;

/// `--mode`: the library's [`Mode`] as clap reads it (in any case), with each value's help.
impl ValueEnum for Mode {
    fn value_variants<'a>() -> &'a [Self] {
        &[Mode::PerOrientation, Mode::Joint, Mode::Both]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            Mode::PerOrientation => PossibleValue::new("per-orientation")
                .help("Each orientation alone, isotropic variants (the thesis's way)"),
            Mode::Joint => PossibleValue::new("joint").help("All orientations together, anisotropic variants with φ0"),
            Mode::Both => PossibleValue::new("both").help("Both"),
        })
    }
}

/// Options of `gonio fit`.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// Session directories or data files (CSV, ASTM, ALTA `.dat`, MERL `.binary`);
    /// a directory holding sessions stands for each of them. Several are fitted
    /// side by side, each into its own results, and ranked together.
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// Comma-separated model names, or `all`.
    #[arg(long, default_value = "all")]
    pub models: String,
    /// Per orientation, joint, or both.
    #[arg(long, value_enum, ignore_case = true, default_value = "both")]
    pub mode: Mode,
    /// Seed of the fitter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Independent GA + polish runs per fit, 1–1000 [default: 4].
    #[arg(long, value_parser = whole(crate::fit::RESTARTS))]
    pub restarts: Option<usize>,
    /// Leave out samples with θi or θo above this, degrees, in (0, 90]; read-back
    /// angles up to 0.05° beyond it are kept (encoder error).
    #[arg(long, default_value_t = 80.0, value_parser = number(Interval::above(0.0, 90.0)))]
    pub max_theta: f64,
    /// Where to write the results (default: `fit/` in the session, or beside the file); created
    /// before the input is read, so a path that cannot be a directory is refused at once.
    /// With several inputs, each keeps its default and this directory receives the
    /// combined `ranking.csv`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Parent selection: roulette, sus, rank[:s] (s in [1, 2]), tournament[:k] (k 1–100).
    #[arg(long, default_value = "tournament:3", value_parser = selection)]
    pub selection: Selection,
    /// Crossover: single-point, two-point, uniform, blend, extrapolate, heuristic.
    #[arg(long, default_value = "uniform", value_parser = crossover)]
    pub crossover: Crossover,
    /// GA population size, 4–100000 [default: the fitter's, see docs/ga-defaults.md].
    #[arg(long, value_parser = whole(ga::POPULATION))]
    pub population: Option<usize>,
    /// GA generation limit, 1–1000000 [default: the fitter's].
    #[arg(long, value_parser = whole(ga::GENERATIONS))]
    pub generations: Option<usize>,
    /// Stop each GA after this many seconds, in (0, 86400] (the fit is then not reproducible from its seed).
    #[arg(long, value_name = "SECONDS", value_parser = number(AGE_S))]
    pub time_limit: Option<f64>,
    /// Channels: Y, or XYZ (one lobe shape, an albedo per channel).
    #[arg(long, default_value = "Y", value_parser = channel)]
    pub channel: Channel,
    /// The measurement's uncertainty budget, a TOML file of `config/budget.toml`'s keys
    /// (default: GSP-SIM's specifications, as that file gives them).
    #[arg(long, value_name = "FILE")]
    pub budget: Option<PathBuf>,
    /// Bootstrap resamples for the noise part of the uncertainty, 0–10000 (0: its
    /// linearised estimate from the residuals).
    #[arg(long, default_value_t = 0, value_parser = whole(crate::fit::BOOTSTRAP))]
    pub bootstrap: usize,
    /// Let the GA search every sample, not a stratified subsample of 40 per
    /// parameter (slower on large data; for checking what the subsample finds).
    #[arg(long)]
    pub full_search: bool,
    /// Fit an adaptive session's rows alike, rather than each weighted by its
    /// share of the plan's grid (the default, so the fit estimates the full grid's).
    #[arg(long)]
    pub equal_weights: bool,
}

/// A value parser for a whole number in `range`: clap's error then names the option.
fn whole(range: RangeInclusive<usize>) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |text| match text.parse::<usize>() {
        Ok(n) if range.contains(&n) => Ok(n),
        _ => Err(format!(
            "must be a whole number from {} to {}",
            range.start(),
            range.end()
        )),
    }
}

/// A value parser for a number in `domain` (never NaN or infinite).
fn number(domain: Interval) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |text| match text.parse::<f64>() {
        Ok(x) if domain.contains(x) => Ok(x),
        _ => Err(format!("must be a number in {domain}")),
    }
}

/// Reads a channel choice, `Y` or `XYZ`.
pub fn channel(text: &str) -> Result<Channel, String> {
    match text.to_ascii_uppercase().as_str() {
        "Y" => Ok(Channel::Y),
        "XYZ" => Ok(Channel::Xyz),
        _ => Err(format!("unknown channel {text:?}; the channels are Y, XYZ")),
    }
}

/// Reads an operator name (`tournament:3`, `rank:1.7`, ...); the error lists the
/// valid names, or the domain of the argument: a rank pressure in [1, 2], a
/// tournament of 1 to 100 (refused outside them, not clamped).
pub fn selection(text: &str) -> Result<Selection, String> {
    let (name, arg) = text.split_once(':').map_or((text, None), |(n, a)| (n, Some(a)));
    Ok(match name.to_ascii_lowercase().as_str() {
        "roulette" => Selection::Roulette,
        "sus" => Selection::Sus,
        "rank" => {
            let a = arg.unwrap_or("1.7");
            let d = ga::RANK_PRESSURE;
            let s = a.parse::<f64>().ok().filter(|s| d.contains(*s));
            Selection::Rank {
                s: s.ok_or_else(|| format!("{text}: the pressure must be a number in {d}"))?,
            }
        }
        "tournament" => {
            let a = arg.unwrap_or("3");
            let r = ga::TOURNAMENT;
            let k = a.parse::<usize>().ok().filter(|k| r.contains(k)).ok_or_else(|| {
                format!(
                    "{text}: the tournament size must be a whole number from {} to {}",
                    r.start(),
                    r.end()
                )
            })?;
            Selection::Tournament { k }
        }
        _ => {
            return Err(format!(
                "unknown selection {text:?}; the selections are: {}",
                crate::fit::ga::SELECTIONS.join(", ")
            ));
        }
    })
}

/// Reads a crossover name; the error lists the valid names.
pub fn crossover(text: &str) -> Result<Crossover, String> {
    Ok(match text.to_ascii_lowercase().as_str() {
        "single-point" => Crossover::SinglePoint,
        "two-point" => Crossover::TwoPoint,
        "uniform" => Crossover::Uniform,
        "blend" => Crossover::Blend,
        "extrapolate" => Crossover::Extrapolate,
        "heuristic" => Crossover::Heuristic,
        _ => {
            return Err(format!(
                "unknown crossover {text:?}; the crossovers are: {}",
                crate::fit::ga::CROSSOVERS.join(", ")
            ));
        }
    })
}

/// Where an input's results go by default: `fit/` in a session, `NAME.fit/` beside a file.
fn default_out(input: &Path) -> PathBuf {
    if input.is_dir() {
        input.join("fit")
    } else {
        input.with_extension("fit")
    }
}

/// The inputs, with each directory that is not itself a session but holds
/// sessions replaced by them, in name order.
fn expand(inputs: &[PathBuf]) -> Vec<PathBuf> {
    let is_session = |p: &Path| p.join(crate::session::MEASUREMENTS).is_file();
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() && !is_session(p) {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .into_iter()
                .flatten()
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|q| q.is_dir() && is_session(q))
                .collect();
            found.sort();
            if !found.is_empty() {
                out.extend(found);
                continue;
            }
        }
        out.push(p.clone());
    }
    out
}

/// The fitter's settings from the options.
fn config(args: &FitArgs) -> Result<FitConfig> {
    let d = FitConfig::default();
    Ok(FitConfig {
        restarts: args.restarts.unwrap_or(d.restarts),
        bootstrap: args.bootstrap,
        ga: crate::fit::GaConfig {
            selection: args.selection,
            crossover: args.crossover,
            population: args.population.unwrap_or(d.ga.population),
            generations: args.generations.unwrap_or(d.ga.generations),
            time_limit_s: args.time_limit,
            ..d.ga.clone()
        },
        channel: args.channel,
        full_search: args.full_search,
        budget: match &args.budget {
            Some(path) => crate::config::load(path)?,
            None => crate::fit::budget::Budget::default(),
        },
        ..d.clone()
    })
}

/// One input fitted and its results written to `out`.
struct Done {
    input: Input,
    fits: Vec<Fitted>,
    found: Vec<Features>,
    out: PathBuf,
}

/// Progress of a long fit on stderr: nothing for the first second; then, on a
/// terminal, a bar naming the fit that runs, and elsewhere a line every ten
/// seconds (a log should not fill with bars).
struct FitProgress {
    start: std::time::Instant,
    bar: Option<indicatif::ProgressBar>,
    last_line: Option<f64>,
    terminal: bool,
}

impl FitProgress {
    fn new() -> FitProgress {
        use std::io::IsTerminal;
        FitProgress {
            start: std::time::Instant::now(),
            bar: None,
            last_line: None,
            terminal: std::io::stderr().is_terminal(),
        }
    }

    /// What to say at `elapsed` seconds, if anything (the bar aside).
    fn line(&mut self, p: &Progress<'_>, elapsed: f64) -> Option<String> {
        let (model, orientation) = p.running?;
        if elapsed < 1.0 || self.last_line.is_some_and(|t| elapsed - t < 10.0) {
            return None;
        }
        self.last_line = Some(elapsed);
        let group = group_name(orientation);
        Some(format!(
            "fitting: {} of {} fits done, now {model} ({group}), {elapsed:.0} s",
            p.done, p.total
        ))
    }

    fn show(&mut self, p: Progress<'_>) {
        let elapsed = self.start.elapsed().as_secs_f64();
        if p.running.is_none() {
            if let Some(bar) = self.bar.take() {
                bar.finish_and_clear();
            }
            return;
        }
        if !self.terminal {
            if let Some(text) = self.line(&p, elapsed) {
                eprintln!("{text}");
            }
            return;
        }
        if elapsed < 1.0 {
            return;
        }
        let bar = self.bar.get_or_insert_with(|| {
            let bar = indicatif::ProgressBar::new(p.total as u64);
            if let Ok(style) =
                indicatif::ProgressStyle::with_template("fitting [{bar:30}] {pos}/{len} {msg} ({elapsed})")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        bar.set_position(p.done as u64);
        if let Some((model, orientation)) = p.running {
            bar.set_message(format!("{model} {}", group_name(orientation)));
        }
    }
}

fn fit_one(path: &Path, out: &Path, args: &FitArgs, cfg: &FitConfig) -> Result<Done> {
    fit_one_observed(path, out, args, cfg, &mut |_| {})
}

fn fit_one_observed(
    path: &Path,
    out: &Path,
    args: &FitArgs,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Done> {
    if !path.exists() {
        return Err(UsageError(format!("{}: no such file or directory", path.display())).into());
    }
    std::fs::create_dir_all(out).map_err(|e| UsageError(format!("--out {}: {e}", out.display())))?;
    let mut input = crate::dataset::read(path, args.max_theta)?;
    if !args.equal_weights
        && let Some(dir) = session_of(path)
    {
        // A manifest that cannot be read costs the weights, not the fit.
        match crate::session::manifest::Manifest::load(&dir.join(crate::session::MANIFEST)) {
            Ok(manifest) => {
                if let Some(w) = super::grid_weights::weigh(&mut input.data, &manifest, &dir, args.max_theta)? {
                    input.source.weights = Some(w.describe());
                }
            }
            Err(e) => eprintln!("{e}: its rows are fitted alike, not by their shares of a grid"),
        }
    }
    input.data.group_by_orientation();
    let fits = fit_all_observed(&input.data, &args.models, args.mode, args.seed, cfg, progress)?;
    let found = features(&input.data);
    write_results(
        out,
        &input.data,
        &fits,
        args.seed,
        Some(&input.source),
        &found,
        &cfg.budget,
    )?;
    Ok(Done {
        input,
        fits,
        found,
        out: out.to_path_buf(),
    })
}

/// The session directory `path` names: the directory itself, or the one
/// holding `path` when it is a session's `measurements.csv`.
fn session_of(path: &Path) -> Option<PathBuf> {
    let dir = if path.is_dir() {
        path.to_path_buf()
    } else if path.file_name().is_some_and(|n| n == crate::session::MEASUREMENTS) {
        path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    } else {
        return None;
    };
    dir.join(crate::session::MANIFEST).is_file().then_some(dir)
}

/// Prints what `gonio fit` says of one fitted input.
fn report(d: &Done, args: &FitArgs) -> Result<()> {
    let Input { data, source } = &d.input;
    outln!("input: {} ({} rows)", source.format, source.rows);
    outln!("channel: {}", source.channel);
    outln!("units: {}", source.units);
    if let Some(w) = &source.weights {
        outln!("weights: {w} (--equal-weights fits them alike)");
    }
    outln!(
        "fitted {} samples ({} left out as invalid, {} beyond {}°), seed {}",
        data.samples.len(),
        data.excluded_invalid,
        data.excluded_grazing,
        args.max_theta,
        args.seed
    );
    out!("{}", ranking_table(&d.fits));
    if !d.found.is_empty() {
        outln!("features of the measured f_r, per incidence:");
        for f in &d.found {
            outln!("  {}", f.line());
        }
    }
    outln!("results in {}", d.out.display());
    Ok(())
}

/// `gonio fit`.
pub fn run(args: FitArgs) -> Result<()> {
    // The models, the budget and every output directory before any work, so a mistyped one costs nothing.
    chosen(&args.models)?;
    let cfg = config(&args)?;
    let inputs = expand(&args.inputs);
    if let [input] = inputs.as_slice() {
        let out = args.out.clone().unwrap_or_else(|| default_out(input));
        let mut shown = FitProgress::new();
        let done = fit_one_observed(input, &out, &args, &cfg, &mut |p| shown.show(p))?;
        return report(&done, &args);
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| UsageError(format!("--out {}: {e}", dir.display())))?;
    }
    // Inputs side by side; each fit spreads over the cores too, and a seed gives the
    // same fit at any thread count, so the order of work changes nothing.
    let results: Vec<Result<Done>> = inputs
        .par_iter()
        .map(|p| fit_one(p, &default_out(p), &args, &cfg))
        .collect();
    let mut failed = 0;
    let mut done: Vec<(String, &Done)> = Vec::new();
    for (p, r) in inputs.iter().zip(&results) {
        outln!("== {}", p.display());
        match r {
            Ok(d) => {
                report(d, &args)?;
                done.push((p.display().to_string(), d));
            }
            Err(e) => {
                failed += 1;
                outln!("not fitted: {e:#}");
            }
        }
        outln!();
    }
    let table: Vec<(String, &[Fitted])> = done.iter().map(|(n, d)| (n.clone(), d.fits.as_slice())).collect();
    out!("{}", combined_table(&table));
    if let Some(dir) = &args.out {
        let path = dir.join("ranking.csv");
        std::fs::write(&path, combined_csv(&table)?).map_err(crate::session::io_err(&path))?;
        outln!("combined ranking in {}", path.display());
    }
    if failed > 0 {
        return Err(UsageError(format!(
            "{failed} of {} inputs could not be fitted (see above)",
            inputs.len()
        ))
        .into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fit_says_nothing_for_a_second_then_a_line_every_ten_seconds() {
        let mut p = FitProgress {
            start: std::time::Instant::now(),
            bar: None,
            last_line: None,
            terminal: false,
        };
        let at = |done| Progress {
            done,
            total: 8,
            running: Some(("silk-ward", Some(45.0))),
        };
        assert_eq!(p.line(&at(0), 0.5), None);
        assert_eq!(
            p.line(&at(1), 1.2).as_deref(),
            Some("fitting: 1 of 8 fits done, now silk-ward (ψ 45°), 1 s")
        );
        assert_eq!(p.line(&at(2), 9.0), None);
        assert!(p.line(&at(3), 11.3).is_some_and(|l| l.starts_with("fitting: 3 of 8")));
        let finished = Progress {
            done: 8,
            total: 8,
            running: None,
        };
        assert_eq!(p.line(&finished, 30.0), None);
    }
}
