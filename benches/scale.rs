//! The fit at scale: `cargo bench --bench scale [-- ROWS]`.
//!
//! Writes a CSV of ROWS samples (default 7 700 000, about 380 MB) that gonio
//! never measured: directions drawn uniformly in solid angle up to θ = 80°, the
//! three orientations one after another, values of a `silk-ward` lobe whose
//! parameters are unlike the simulator's sample's, with 1 % noise. Then, as a
//! user would, it runs `gonio fit` on it (the release binary, whole process):
//!
//! - `--models lambert --mode joint` and `--models silk-ward --mode joint`,
//!   three runs each, quoting the median wall time and the peak resident memory
//!   (the child's `ru_maxrss`);
//! - on a 300 000-sample file of the same kind, each model fitted as above and
//!   with `--full-search` (the GA on every sample), printing both results and
//!   whether they agree within the uncertainty gonio reports.
//!
//! Not a criterion bench: one run of a big fit takes seconds and its memory is
//! what is measured, so each run is its own process. With `SCALE_KEEP=PATH` in
//! the environment it only writes the CSV, to PATH, for profiling a fit of it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use gonio::brdf::models::model;
use gonio::units::Vec3;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// The truth of the synthetic data (`silk-ward`'s parameter order).
const TRUTH: [f64; 8] = [0.35, 1.1, 0.8, 0.15, 0.08, 0.12, 0.3, 25.0];

/// Writes `rows` synthetic samples to `path`.
fn write_csv(path: &Path, rows: usize) {
    let m = model("silk-ward").expect("silk-ward exists");
    let file = std::fs::File::create(path).expect("the CSV can be created");
    let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
    writeln!(
        out,
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg,brdf_Y_sr,orientation_deg"
    )
    .unwrap();
    const BLOCK: usize = 1 << 16;
    let cos_max = 80f64.to_radians().cos();
    for batch in (0..rows.div_ceil(BLOCK)).collect::<Vec<_>>().chunks(16) {
        let texts: Vec<String> = batch
            .par_iter()
            .map(|b| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(*b as u64);
                let mut text = String::new();
                for i in b * BLOCK..((b + 1) * BLOCK).min(rows) {
                    let mut dir = || {
                        let theta = (1.0 - rng.random::<f64>() * (1.0 - cos_max)).acos().to_degrees();
                        (theta, rng.random::<f64>() * 360.0 - 180.0)
                    };
                    let ((ti, pi), (to, po)) = (dir(), dir());
                    let f = m.eval(&TRUTH, Vec3::from_polar_deg(ti, pi), Vec3::from_polar_deg(to, po));
                    let z: f64 = StandardNormal.sample(&mut rng);
                    let orientation = [0, 45, 90][i * 3 / rows];
                    text.push_str(&format!(
                        "{ti:.4},{pi:.4},{to:.4},{po:.4},{:.6e},{orientation}\n",
                        f * (1.0 + 0.01 * z)
                    ));
                }
                text
            })
            .collect();
        for t in texts {
            out.write_all(t.as_bytes()).unwrap();
        }
    }
    out.flush().unwrap();
}

/// One `gonio fit` run: wall seconds, peak resident memory in MB, and the summary.
fn fit(csv: &Path, models: &str, extra: &[&str], out: &Path) -> (f64, f64, toml::Table) {
    let me = std::env::current_exe().expect("the bench knows its path");
    let gonio = PathBuf::from(env!("CARGO_BIN_EXE_gonio"));
    let start = Instant::now();
    // The bench itself, as `--child`, runs gonio and reports its ru_maxrss alone.
    let run = Command::new(me)
        .arg("--child")
        .arg(gonio)
        .args(["fit"])
        .arg(csv)
        .args(["--models", models, "--mode", "joint", "--out"])
        .arg(out)
        .args(extra)
        .stderr(Stdio::inherit())
        .output()
        .expect("the fit runs");
    let wall = start.elapsed().as_secs_f64();
    assert!(run.status.success(), "gonio fit failed");
    let text = String::from_utf8_lossy(&run.stdout);
    let kb: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("maxrss_kb "))
        .and_then(|v| v.trim().parse().ok())
        .expect("the child reports its memory");
    let summary: toml::Table = std::fs::read_to_string(out.join("summary.toml"))
        .expect("summary.toml")
        .parse()
        .expect("it parses");
    (wall, kb / 1024.0, summary)
}

/// The parameters and their uncertainties of the first fit of a summary.
fn params(summary: &toml::Table) -> Vec<(String, f64, f64)> {
    let fit = &summary["fits"].as_array().expect("fits")[0];
    let (p, u) = (fit["params"].as_table().unwrap(), fit["u"].as_table().unwrap());
    p.iter()
        .map(|(k, v)| {
            let u = u.get(k).and_then(|u| u.as_float()).unwrap_or(0.0);
            (k.clone(), v.as_float().unwrap_or(f64::NAN), u)
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--child") {
        let status = Command::new(&args[2])
            .args(&args[3..])
            .stdout(Stdio::null())
            .status()
            .expect("gonio runs");
        let usage = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN).expect("rusage");
        println!("maxrss_kb {}", usage.max_rss());
        std::process::exit(status.code().unwrap_or(1));
    }
    // `cargo bench` passes `--bench`; a number is the row count.
    let rows: usize = args.iter().skip(1).find_map(|a| a.parse().ok()).unwrap_or(7_700_000);
    let dir = tempfile::tempdir().expect("a temporary directory");
    if let Ok(keep) = std::env::var("SCALE_KEEP") {
        write_csv(Path::new(&keep), rows);
        return;
    }
    let big = dir.path().join("big.csv");
    let t = Instant::now();
    write_csv(&big, rows);
    let size = std::fs::metadata(&big).map(|m| m.len()).unwrap_or(0);
    println!(
        "wrote {rows} samples ({:.0} MB) in {:.1} s",
        size as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    println!("| fit of {rows} samples | median wall (3 runs) | peak memory | bytes per sample | cost |");
    println!("|---|---|---|---|---|");
    for models in ["lambert", "silk-ward"] {
        let runs: Vec<(f64, f64, toml::Table)> = (0..3)
            .map(|_| fit(&big, models, &[], &dir.path().join("out")))
            .collect();
        let wall = median(runs.iter().map(|r| r.0).collect());
        let mem = runs.iter().map(|r| r.1).fold(0.0, f64::max);
        let cost = runs[0].2["fits"].as_array().unwrap()[0]["log"]
            .as_float()
            .unwrap_or(f64::NAN);
        println!(
            "| {models} joint | {wall:.2} s | {mem:.0} MB | {:.0} | {cost:.4e} |",
            mem * 1024.0 * 1024.0 / rows as f64
        );
    }
    drop(big);
    let small = dir.path().join("small.csv");
    let n = 300_000;
    write_csv(&small, n);
    println!("\nsubsampled search against the GA on every sample, {n} samples, joint:");
    for models in ["lambert", "silk-ward"] {
        let (ws, _, sub) = fit(&small, models, &[], &dir.path().join("sub"));
        let (wf, _, full) = fit(&small, models, &["--full-search"], &dir.path().join("full"));
        println!("{models}: subsample {ws:.1} s, full search {wf:.1} s");
        println!("| parameter | subsample | full search | difference / u | truth |");
        println!("|---|---|---|---|---|");
        let names = model(models).unwrap().params();
        for ((name, a, u), (_, b, _)) in params(&sub).into_iter().zip(params(&full)) {
            let truth = match models {
                "silk-ward" => names
                    .iter()
                    .position(|q| q.name == name)
                    .map_or(String::new(), |i| format!("{}", TRUTH[i])),
                _ => String::new(),
            };
            let ratio = if u > 0.0 {
                format!("{:.2}", (a - b).abs() / u)
            } else {
                "–".into()
            };
            println!("| {name} | {a:.5} ± {u:.1e} | {b:.5} | {ratio} | {truth} |");
        }
    }
}
