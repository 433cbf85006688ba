//! Adaptive sweeps against the full grid: `cargo bench --bench adaptive [-- SEEDS]`.
//!
//! For each simulated sample — the default woven fabric (crêpe de chine, none
//! of the fitted models) and `silk-ward` (one of them, so its truth is known)
//! — and each seed (default 1 and 2), runs with the release binary, as a user would:
//!
//! 1. `gonio sweep` of the default 1 146-point grid;
//! 2. `gonio sweep --adaptive` with the plan's defaults;
//! 3. on the fabric, `--adaptive` with a time budget of a third of the full
//!    grid's measuring time (its defaults never stop there: no model fits the
//!    fabric within the noise, see the table);
//! 4. on the fabric, for reference, a plain sweep of the grid with its views
//!    10° apart rather than 2° (what a coarser fixed grid gives in about as
//!    little time);
//!
//! then fits each session jointly with the model the adaptive sweep judged by
//! (`microcylinder` on the fabric, `silk-ward` on silk-ward) and prints, per
//! run: instrument time (all of it, and after the lamp's warm-up, which no
//! sweep can shorten), points, why it stopped, and each parameter's difference
//! from the full grid's fit in units of the adaptive fit's reported
//! uncertainty (|Δ|/u; at most 1 everywhere is "the same accuracy within the
//! reported uncertainty"), and for silk-ward the same against the truth.
//!
//! First, the full grid over a 38 400-baud link, fetching each spectrum after
//! the next move and during it (`[pipeline] fetch_during_move`), and the same
//! on the simulated PR-655 rig (`[pipeline] rigs`).
//!
//! Instrument time is read from each session's transcript (the time of its
//! last entry, the park, and of the lamp's READY, on the simulator's clock), so it
//! is what the instrument would spend, not the program's wall time. The
//! simulator's clock stands still while the sweep fits between rounds, so each
//! run also prints its wall time: nearly all of it those fits, which a real
//! instrument would wait through on top of its instrument time.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What one run left: instrument seconds, seconds after warm-up, points, why it ended, the fit.
struct Run {
    total_s: f64,
    measuring_s: f64,
    points: usize,
    /// The sweep's wall time: the simulator's clock is virtual, so this is
    /// nearly all the fits between rounds, which a real instrument waits through.
    wall_s: f64,
    ended: String,
    params: Vec<(String, f64)>,
    u: Vec<(String, f64)>,
}

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn run(cmd: &mut Command) {
    let out = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .expect("gonio runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The seconds column of a transcript entry (`<utc> <seconds> <dir> …`).
fn entry_s(line: &str) -> Option<f64> {
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The seconds of a transcript's last entry: the instrument time of its session.
fn last_entry_s(transcript: &str) -> f64 {
    transcript.lines().filter_map(entry_s).fold(0.0, f64::max)
}

/// A `[table]` of `key = number` lines of a fit's summary.
fn table(text: &str, name: &str) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    let mut inside = false;
    for l in text.lines() {
        if l.starts_with('[') {
            inside = l.trim() == format!("[fits.{name}]");
            continue;
        }
        if inside && let Some((k, v)) = l.split_once(" = ") {
            out.push((k.trim().to_string(), v.trim().parse().unwrap_or(f64::NAN)));
        }
    }
    out
}

fn measure(dir: &Path, seed: u64, sim: Option<&Path>, plan: Option<&Path>, adaptive: bool, model: Option<&str>) -> Run {
    let mut c = gonio();
    c.arg("sweep").arg("--seed").arg(seed.to_string()).arg("--out").arg(dir);
    if let Some(s) = sim {
        c.arg("--sim-config").arg(s);
    }
    if let Some(p) = plan {
        c.arg("--config").arg(p);
    }
    if adaptive {
        c.arg("--adaptive");
    }
    let started = std::time::Instant::now();
    run(&mut c);
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(model) = model {
        run(gonio().arg("fit").arg(dir).args(["--models", model, "--mode", "joint"]));
    }
    let transcript = std::fs::read_to_string(dir.join("transcript.log")).expect("a transcript");
    let total_s = last_entry_s(&transcript);
    // The warm-up ends with the lamp's READY.
    let warm = transcript
        .lines()
        .find(|l| l.contains(" < @02 ") && l.contains(" READY"))
        .and_then(entry_s)
        .unwrap_or(0.0);
    let manifest = std::fs::read_to_string(dir.join("manifest.toml")).expect("a manifest");
    let ended = manifest
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("ended_because = "))
        .unwrap_or("?")
        .trim_matches('"')
        .to_string();
    let points = rows_in(dir);
    let summary = std::fs::read_to_string(dir.join("fit/summary.toml")).unwrap_or_default();
    Run {
        total_s,
        measuring_s: total_s - warm,
        wall_s,
        points,
        ended,
        params: table(&summary, "params"),
        u: table(&summary, "u"),
    }
}

/// The default grid on the simulated rig of `profile`, seed 1, with `plan`:
/// instrument seconds (a rig has no lamp warm-up to leave out) and points.
fn rig_grid(dir: &Path, profile: &Path, plan: &Path) -> (f64, usize) {
    if !plan.exists() {
        std::fs::write(plan, "").expect("writable");
    }
    run(gonio()
        .args(["sweep", "--sim", "--seed", "1", "--instrument"])
        .arg(profile)
        .arg("--config")
        .arg(plan)
        .arg("--out")
        .arg(dir));
    let transcript = std::fs::read_to_string(dir.join("transcript.log")).expect("a transcript");
    (last_entry_s(&transcript), rows_in(dir))
}

/// The rows of a session's `measurements.csv`.
fn rows_in(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("measurements.csv"))
        .expect("rows")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count()
        - 1
}

fn minutes(s: f64) -> String {
    format!("{:.1} min", s / 60.0)
}

/// Each parameter's |a − b|/u, with u the adaptive fit's reported uncertainty.
fn deviations(a: &Run, b: &[(String, f64)]) -> Vec<(String, f64)> {
    a.params
        .iter()
        .map(|(k, v)| {
            let other = b.iter().find(|(n, _)| n == k).map_or(f64::NAN, |x| x.1);
            let u = a.u.iter().find(|(n, _)| n == k).map_or(f64::NAN, |x| x.1);
            (k.clone(), (v - other).abs() / u)
        })
        .collect()
}

fn show(label: &str, r: &Run, full: &Run, truth: Option<&[(String, f64)]>) {
    let dev = deviations(r, &full.params);
    let worst = dev.iter().fold(0.0f64, |m, (_, d)| m.max(*d));
    let list: Vec<String> = dev.iter().map(|(k, d)| format!("{k} {d:.2}")).collect();
    println!(
        "  {label:<22} {:>5} points  {:>9} ({:>9} after warm-up, {:.2} of the grid's; {:.0} s of wall time)  ended: {}",
        r.points,
        minutes(r.total_s),
        minutes(r.measuring_s),
        r.measuring_s / full.measuring_s,
        r.wall_s,
        r.ended
    );
    println!(
        "  {:<22} |Δ|/u against the full grid: max {worst:.2} ({})",
        "",
        list.join(", ")
    );
    if let Some(t) = truth {
        let dev = deviations(r, t);
        let worst = dev.iter().fold(0.0f64, |m, (_, d)| m.max(*d));
        let list: Vec<String> = dev.iter().map(|(k, d)| format!("{k} {d:.2}")).collect();
        println!(
            "  {:<22} |Δ|/u against the truth:     max {worst:.2} ({})",
            "",
            list.join(", ")
        );
    }
}

/// `silk-ward`'s true parameters in Y: the simulator's `[sample]` values, ρd the
/// D65/10° Y-weighted mean of its spectrum (the lobe is uncoloured).
fn silk_ward_truth() -> Vec<(String, f64)> {
    use gonio::color::{Colorimetry, Weights};
    let s = gonio::sim::config::SampleConfig::silk_ward();
    let at = |nm: f64| {
        let r = &s.rho_d;
        let k = r.iter().position(|p| p[0] >= nm).unwrap_or(r.len() - 1).max(1);
        let (a, b) = (r[k - 1], r[k]);
        a[1] + (b[1] - a[1]) * ((nm - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0)
    };
    let channels: Vec<f64> = (0..41).map(|i| at(380.0 + 10.0 * f64::from(i))).collect();
    let rho_d = Weights::new(Colorimetry::default()).xyz(&channels).y / 100.0;
    [
        ("rho_d", rho_d),
        ("k", s.k),
        ("c_r", s.c_r),
        ("w_r", s.w_r),
        ("rho_s", s.rho_s),
        ("alpha_x", s.alpha_x),
        ("alpha_y", s.alpha_y),
        ("phi0_deg", s.phi0_deg),
    ]
    .map(|(k, v)| (k.to_string(), v))
    .to_vec()
}

fn main() {
    let seeds: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect::<Vec<_>>();
    let seeds = if seeds.is_empty() { vec![1, 2] } else { seeds };
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let base: PathBuf = tmp.path().to_path_buf();
    let silk_sim = base.join("silk-ward.toml");
    std::fs::write(&silk_sim, "[sample]\nmodel = \"silk-ward\"\n").expect("writable");
    let truth = silk_ward_truth();
    // The full grid over a link at GSP's default 38 400 baud (the built-in
    // simulator's link is ideal unless told), fetching each spectrum after the
    // next move and during it.
    let link = base.join("link.toml");
    std::fs::write(&link, "[link]\nbaud = 38400\n").expect("writable");
    let after = base.join("after.toml");
    std::fs::write(&after, "[pipeline]\nfetch_during_move = false\n").expect("writable");
    let plain = measure(&base.join("fetch-after"), 1, Some(&link), Some(&after), false, None);
    let overlapped = measure(&base.join("fetch-during"), 1, Some(&link), None, false, None);
    println!("full grid at 38 400 baud, seed 1");
    for (label, r) in [("fetch after the move", &plain), ("fetch during the move", &overlapped)] {
        println!(
            "  {label:<22} {:>5} points  {:>9} ({:>9} after warm-up)",
            r.points,
            minutes(r.total_s),
            minutes(r.measuring_s)
        );
    }
    println!(
        "  saved {:.1} s, {:.3} s a point, {:.1} % of the measuring time",
        plain.measuring_s - overlapped.measuring_s,
        (plain.measuring_s - overlapped.measuring_s) / plain.points as f64,
        100.0 * (1.0 - overlapped.measuring_s / plain.measuring_s)
    );
    // A rig of separate controllers (Zaber, SMC100, PR-655): the PR-655 holds
    // its spectrum (`M0`) and sends it (`D5`) while the stages move on.
    let profile = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/instrument/lab-goniometer.toml");
    let in_turn = base.join("rig-in-turn.toml");
    std::fs::write(&in_turn, "[pipeline]\nrigs = false\n").expect("writable");
    let rig_plain = rig_grid(&base.join("rig-after"), &profile, &in_turn);
    let rig_overlapped = rig_grid(&base.join("rig-during"), &profile, &base.join("none.toml"));
    println!("full grid on the PR-655 rig ({}), seed 1", profile.display());
    for (label, (s, n)) in [
        ("fetch after the move", rig_plain),
        ("fetch during the move", rig_overlapped),
    ] {
        println!("  {label:<22} {n:>5} points  {:>9}", minutes(s));
    }
    println!(
        "  saved {:.1} s, {:.3} s a point, {:.1} % of the measuring time",
        rig_plain.0 - rig_overlapped.0,
        (rig_plain.0 - rig_overlapped.0) / rig_plain.1 as f64,
        100.0 * (1.0 - rig_overlapped.0 / rig_plain.0)
    );
    for seed in seeds {
        println!("seed {seed}");
        for (name, sim, model) in [
            ("crepe de chine", None, "microcylinder"),
            ("silk-ward", Some(silk_sim.as_path()), "silk-ward"),
        ] {
            println!(" sample {name}, fitted with {model}");
            let dir = base.join(format!("{name}-{seed}"));
            let full = measure(&dir.join("full"), seed, sim, None, false, Some(model));
            let t = (name == "silk-ward").then_some(truth.as_slice());
            show("full grid", &full, &full, t);
            let adaptive = measure(&dir.join("adaptive"), seed, sim, None, true, Some(model));
            show("adaptive", &adaptive, &full, t);
            if name != "silk-ward" {
                let plan = dir.join("third.toml");
                std::fs::write(
                    &plan,
                    format!(
                        "[adaptive]\nenabled = true\nmax_time_s = {:.0}\n",
                        // The budget counts the chooser's estimate, from home, without the warm-up.
                        full.measuring_s / 3.0
                    ),
                )
                .expect("writable");
                let third = measure(&dir.join("third"), seed, sim, Some(&plan), true, Some(model));
                show("adaptive, 1/3 budget", &third, &full, t);
                // For reference, not adaptive: the same grid with a view every 10° rather than 2°.
                let coarse = dir.join("views-10.toml");
                std::fs::write(
                    &coarse,
                    "[geometry]\nview_deg = { start = -80.0, stop = 80.0, step = 10.0 }\n",
                )
                .expect("writable");
                let plain = measure(&dir.join("views-10"), seed, sim, Some(&coarse), false, Some(model));
                show("plain, views 10° apart", &plain, &full, t);
            }
        }
    }
}
