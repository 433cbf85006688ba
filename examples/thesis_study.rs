//! The seed thesis's study redone on an independent sample: the default plan
//! measured on the simulator's woven-cloth fabrics (silk crêpe de chine, silk
//! shot), and every model of the thesis, `silk-ward`, `ward-gmd` and the two
//! cloth models fitted per orientation and jointly, ranked on every metric.
//!
//! ```sh
//! cargo run --release --example thesis_study                                   # the tables, on stdout
//! cargo run --release --example thesis_study -- --write docs/thesis-study.md   # replace the tables in the document
//! cargo run --release --example thesis_study -- --check docs/thesis-study.md   # exit 1 if the document's tables are stale
//! ```
//!
//! Everything is seeded (the simulator's seed 1, the fits' seed 1), so a run
//! gives the same tables on any machine with the same build.

use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use gonio::dataset::events::dataset_from_events;
use gonio::driver::Driver;
use gonio::fit::FitConfig;
use gonio::fit::results;
use gonio::fit::run::{Fitted, Mode, fit_all_with};
use gonio::sim::SimConfig;
use gonio::sim::config::SampleModel;
use gonio::sweep::event::Collect;
use gonio::sweep::plan::SweepConfig;
use gonio::sweep::runner::{Progress, Runner};

/// The models compared: the thesis's six (Ward as `ward-iso` per orientation and
/// `ward-aniso` jointly), Lambert as the floor, the thesis's modified Ward as
/// reconstructed (`silk-ward`), its generalisation and the two cloth models.
const MODELS: &str = "lambert,phong,blinn-phong,ward-iso,ward-aniso,ward-duer,cook-torrance,oren-nayar,silk-ward,ward-gmd,microcylinder,sheen";

const BEGIN: &str = "<!-- tables: cargo run --release --example thesis_study -- --write docs/thesis-study.md -->";
const END: &str = "<!-- end of tables -->";

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let tables = tables();
    match args.as_slice() {
        [] => print!("{tables}"),
        [flag, path] if flag == "--write" || flag == "--check" => {
            let doc = std::fs::read_to_string(path).unwrap_or_else(|e| fail(&format!("{path}: {e}")));
            let (Some(b), Some(e)) = (doc.find(BEGIN), doc.find(END)) else {
                fail(&format!("{path}: no table markers ({BEGIN} … {END})"));
            };
            let fresh = format!("{}{BEGIN}\n{tables}{}", &doc[..b], &doc[e..]);
            if flag == "--write" {
                std::fs::write(path, fresh).unwrap_or_else(|e| fail(&format!("{path}: {e}")));
            } else if fresh != doc {
                fail(&format!(
                    "{path}: its tables differ from a fresh run; regenerate them with --write"
                ));
            } else {
                println!("{path}: the tables match a fresh run");
            }
        }
        _ => fail("usage: thesis_study [--write FILE | --check FILE]"),
    }
}

fn fail(msg: &str) -> ! {
    eprintln!("thesis_study: {msg}");
    std::process::exit(1)
}

/// Every table of the study, as Markdown.
fn tables() -> String {
    let mut out = String::new();
    for sample in [SampleModel::SilkCrepeDeChine, SampleModel::SilkShot] {
        let (fits, data) = study(sample);
        let _ = writeln!(out, "\n### {}\n", sample.name());
        for group in ["ψ 0°", "ψ 45°", "ψ 90°", "joint"] {
            let mut rows: Vec<&Fitted> = fits.iter().filter(|f| results::group(f) == group).collect();
            // Per orientation the isotropic Ward stands for Ward; jointly the anisotropic one.
            rows.retain(|f| !(group == "joint" && f.fit.model == "ward-iso"));
            rows.retain(|f| !(group != "joint" && f.fit.model == "ward-aniso"));
            rows.sort_by(|a, b| a.fit.metrics.log.total_cmp(&b.fit.metrics.log));
            let n = rows.first().map_or(0, |f| {
                data.samples
                    .iter()
                    .filter(|s| f.orientation.is_none_or(|o| s.orientation == o))
                    .count()
            });
            let _ = writeln!(out, "{group}, {n} samples:\n");
            let _ = writeln!(
                out,
                "| rank | model | log | rms_cos (sr⁻¹) | rms_cbrt | max_err (sr⁻¹) | ΔE00 mean | parameters |"
            );
            let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
            for (k, f) in rows.iter().enumerate() {
                let m = &f.fit.metrics;
                let de = f.de00.map_or("–".to_string(), |(mean, _)| format!("{mean:.2}"));
                let params = gonio::brdf::models::any_model(f.fit.model)
                    .map(|model| {
                        model
                            .params()
                            .iter()
                            .zip(&f.fit.params)
                            .map(|(p, v)| format!("{}={}", p.name, short(*v)))
                            .collect::<Vec<_>>()
                            .join(" ")
                    })
                    .unwrap_or_default();
                let _ = writeln!(
                    out,
                    "| {} | {} | {:.3e} | {:.3e} | {:.4} | {:.4} | {de} | {params} |",
                    k + 1,
                    f.fit.model,
                    m.log,
                    m.rms_cos,
                    m.rms_cbrt,
                    m.max_err
                );
            }
            let _ = writeln!(out);
        }
    }
    out
}

fn short(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e4) {
        format!("{v:.2e}")
    } else {
        format!("{v:.4}")
    }
}

/// The default plan measured on the simulator holding `sample`, then every model fitted both ways.
fn study(sample: SampleModel) -> (Vec<Fitted>, gonio::fit::Dataset) {
    let mut sim = SimConfig::default();
    sim.sample.model = sample;
    let cfg = SweepConfig::default();
    let plan = cfg.plan().unwrap_or_else(|e| fail(&format!("the default plan: {e}")));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap_or_else(|e| fail(&e.to_string()));
    let mut sink = Collect::default();
    rt.block_on(async {
        let (host, _task) = gonio::sim::spawn_in_memory(sim);
        let mut d = Driver::new(host);
        Runner::new(&mut d, &cfg, &plan, &mut sink, Arc::new(AtomicBool::new(false)))
            .run(&Progress::default())
            .await
            .unwrap_or_else(|e| fail(&format!("the sweep: {e}")))
    });
    let data = dataset_from_events(&sink.0, 80.0);
    eprintln!("{}: {} samples measured; fitting", sample.name(), data.samples.len());
    let fits =
        fit_all_with(&data, MODELS, Mode::Both, 1, &FitConfig::default()).unwrap_or_else(|e| fail(&e.to_string()));
    (fits, data)
}
