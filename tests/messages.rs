//! What gonio tells its users: the report's account of an unfinished session,
//! help texts and error messages in words (never a Rust `Debug` name), and
//! choices typed in any case.

use std::path::{Path, PathBuf};

use crate::report::clean;
use std::process::{Command, Output};

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn the_report_of_a_killed_session_counts_the_rows_on_disk_and_says_what_happened() {
    // As a SIGKILL after 9 rows leaves it: the manifest as the run started
    // (nothing counted, no end) and 9 whole rows, with or without a torn tenth.
    for torn in [false, true] {
        let tmp = tempfile::tempdir().unwrap();
        let s = clean(tmp.path());
        let manifest = std::fs::read_to_string(s.join("manifest.toml")).unwrap();
        let manifest = manifest
            .replace("status = \"complete\"", "status = \"running\"")
            .replace("points_measured = 36", "points_measured = 0")
            .replace("measured = 36\n", "measured = 0\n")
            .replace("ended_because = \"every planned point measured\"\n", "");
        let manifest: String = manifest
            .lines()
            .filter(|l| !l.starts_with("ended ="))
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(s.join("manifest.toml"), manifest).unwrap();
        let meas = std::fs::read_to_string(s.join("measurements.csv")).unwrap();
        let mut kept = String::new();
        let mut rows = 0;
        for l in meas.lines() {
            if l.starts_with('#') || l.starts_with("seq") || l.is_empty() {
                kept.push_str(l);
                kept.push('\n');
            } else if rows < 9 {
                kept.push_str(l);
                kept.push('\n');
                rows += 1;
            } else {
                if torn {
                    kept.push_str(&l[..l.len() / 2]);
                }
                break;
            }
        }
        std::fs::write(s.join("measurements.csv"), kept).unwrap();

        let out = gonio().arg("report").arg(&s).output().unwrap();
        assert!(out.status.success(), "torn {torn}: {}", text(&out));
        let page = std::fs::read_to_string(s.join("report/index.html")).unwrap();
        assert!(page.contains("9 of 36 planned points were measured"), "{page}");
        assert!(page.contains("9 measured of 36 planned"), "{page}");
        assert!(
            page.contains("without closing the session (killed, crashed or lost power)"),
            "{page}"
        );
        assert!(page.contains("9 points"), "the run's own count: {page}");
        assert!(
            !page.contains("status Running") && !page.contains(">Running<"),
            "{page}"
        );
    }
}

#[test]
fn the_report_of_a_stopped_session_says_it_was_interrupted_and_why() {
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    let manifest = std::fs::read_to_string(s.join("manifest.toml"))
        .unwrap()
        .replace("status = \"complete\"", "status = \"interrupted\"")
        .replace("every planned point measured", "stopped on request");
    std::fs::write(s.join("manifest.toml"), manifest).unwrap();
    let out = gonio().arg("report").arg(&s).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let page = std::fs::read_to_string(s.join("report/index.html")).unwrap();
    assert!(page.contains("interrupted (stopped on request)"), "{page}");
    assert!(!page.contains("Interrupted"), "{page}");
}

/// No Rust `Debug` rendering of gonio's types in `s`.
fn no_debug_names(s: &str) {
    for pat in [
        "Pose {", "Off", "Ready", "Warmup(", "Torn", "Garble", "untagged", "[0.0",
    ] {
        assert!(!s.contains(pat), "a Debug name ({pat}) reaches the user:\n{s}");
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_malformed_angle_set_says_what_is_expected_at_its_file_line_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(
        tmp.path(),
        "sweep.toml",
        "[geometry]\nincidence_deg = [0, 15]\nview_deg = { start = -80, stop = 80 }\n",
    );
    let out = gonio().args(["plan", "--config"]).arg(&cfg).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains(&format!("{}:3:", cfg.display())), "{t}");
    assert!(t.contains("key `geometry.view_deg`"), "{t}");
    assert!(
        t.contains("a list of angles") && t.contains("{ start = -80, stop = 80, step = 2 }"),
        "{t}"
    );
    no_debug_names(&t);
}

#[test]
fn a_partial_colorimetry_section_takes_the_defaults_for_the_rest() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(tmp.path(), "sweep.toml", "[colorimetry]\nilluminant = \"A\"\n");
    let out = gonio().args(["plan", "--config"]).arg(&cfg).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
}

#[test]
fn a_sample_named_without_a_description_does_not_keep_the_silks() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(tmp.path(), "sweep.toml", "[sample]\nname = \"velvet\"\n");
    let out = gonio().args(["plan", "--config"]).arg(&cfg).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let t = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(t.contains("sample       velvet\n"), "{t}");
    assert!(!t.contains("silk"), "{t}");
    // The default sample keeps its description, and a description given is kept.
    let cfg = write(tmp.path(), "sweep.toml", "[sample]\ndescription = \"cut pile\"\n");
    let out = gonio().args(["plan", "--config"]).arg(&cfg).output().unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("sample       silk — cut pile"),
        "{}",
        text(&out)
    );
}

fn run(args: &[&str]) -> Output {
    gonio().args(args).output().unwrap()
}

#[test]
fn identify_and_plan_say_poses_lamp_states_and_angles_in_words() {
    let out = run(&["identify", "--sim"]);
    assert!(out.status.success(), "{}", text(&out));
    let t = String::from_utf8_lossy(&out.stdout).to_string();
    // Wherever the arms stand before homing, in words.
    assert!(t.contains("positions     θi ") && t.contains("°, tilt "), "{t}");
    assert!(t.contains("lamp          off"), "{t}");
    no_debug_names(&t);
    let out = run(&["plan"]);
    assert!(out.status.success(), "{}", text(&out));
    let t = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(t.contains("incidences   0°, 15°, 30°, 45°, 60°"), "{t}");
    no_debug_names(&t);
}

#[test]
fn poses_lamp_states_noise_and_faults_display_in_words() {
    use gonio::protocol::codec::NoiseKind;
    use gonio::protocol::command::{LampState, Pose};
    let p = Pose {
        inc: 12.0,
        rcv: -30.0,
        tilt: 0.0,
        rot: 45.0,
    };
    assert_eq!(p.to_string(), "θi 12°, θv −30°, tilt 0°, ψ 45°");
    assert_eq!(LampState::Warmup(41.6).to_string(), "warming up (42 s left)");
    assert_eq!(LampState::Fault.to_string(), "fault");
    assert_eq!(NoiseKind::Torn.to_string(), "torn");
    assert_eq!(gonio::sim::config::FaultKind::GarbleIn.to_string(), "garble_in");
}

#[test]
fn a_fault_scheduled_at_0_is_named_as_the_config_writes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(
        tmp.path(),
        "sim.toml",
        "[faults]\nschedule = [{ at = 0, fault = \"garble\" }]\n",
    );
    let out = gonio()
        .args(["sim", "--config"])
        .arg(&cfg)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains("garble at 0"), "{t}");
    no_debug_names(&t);
}

#[test]
fn choices_are_read_in_any_case_and_export_groups_in_the_reports_form_too() {
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    let out = gonio()
        .args([
            "fit",
            "--models",
            "LAMBERT,Phong",
            "--mode",
            "Per-Orientation",
            "--channel",
            "y",
        ])
        .args([
            "--generations",
            "2",
            "--restarts",
            "1",
            "--selection",
            "Tournament:2",
            "--crossover",
            "UNIFORM",
        ])
        .arg(&s)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let out = gonio().args(["export", "--format", "JSON"]).arg(&s).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(s.join("export/params.json").exists());
    for group in ["psi0", "ψ 0°", "PSI90"] {
        let out = gonio()
            .args(["export", "--format", "Explorer", "--model", "Lambert", "--group", group])
            .arg(&s)
            .output()
            .unwrap();
        assert!(out.status.success(), "--group {group}: {}", text(&out));
    }
    // An unknown value is refused with the valid ones listed.
    let out = gonio()
        .args([
            "export", "--format", "explorer", "--model", "lambert", "--group", "psi45",
        ])
        .arg(&s)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).contains("lambert (ψ 0°)"), "{}", text(&out));
    let out = gonio().args(["export", "--format", "csv"]).arg(&s).output().unwrap();
    assert!(
        text(&out).contains("toml, json, merl, explorer, astm"),
        "{}",
        text(&out)
    );
}

#[test]
fn replay_help_and_errors_name_what_it_writes_and_the_flags_it_has() {
    let out = run(&["replay", "--help"]);
    let t = text(&out);
    assert!(
        t.contains("<session>.replay") && t.contains("<session>.reprocessed"),
        "{t}"
    );
    let tmp = tempfile::tempdir().unwrap();
    let s = clean(tmp.path());
    let taken = tmp.path().join("taken");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::copy(s.join("manifest.toml"), taken.join("manifest.toml")).unwrap();
    let out = gonio().arg("replay").arg(&s).arg("--out").arg(&taken).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let t = text(&out);
    assert!(!t.contains("--resume") && t.contains("choose another --out"), "{t}");
}

#[test]
fn the_docs_name_flags_that_exist() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sim = std::fs::read_to_string(root.join("config/sim.toml")).unwrap();
    assert!(
        !sim.contains("demo --config") && sim.contains("demo --sim-config"),
        "{sim}"
    );
    assert!(text(&run(&["demo", "--help"])).contains("--sim-config"));
    assert!(text(&run(&["sweep", "--help"])).contains("--sim-config"));
    assert!(text(&run(&["fit", "--help"])).contains("--max-theta"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let row = |cmd: &str| {
        readme
            .lines()
            .find(|l| l.starts_with(&format!("| `gonio {cmd} [")) || l.starts_with(&format!("| `gonio {cmd} INPUT")))
            .unwrap_or_else(|| panic!("no README row for {cmd}"))
            .to_string()
    };
    assert!(row("sweep").contains("--sim-config"), "{}", row("sweep"));
    assert!(row("fit").contains("--max-theta"), "{}", row("fit"));
}

/// Every text file of the repository outside `target/` and `.git/`.
fn repo_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if p.is_dir() {
            if !["target", ".git", "data", "sessions"].contains(&name.as_str()) {
                repo_files(&p, out);
            }
        } else if [".rs", ".md", ".toml", ".py"].iter().any(|x| name.ends_with(x)) {
            out.push(p);
        }
    }
}

#[test]
fn the_model_document_the_code_cites_is_in_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("docs/models.md")).expect("docs/models.md");
    for section in ["## 4", "## 5"] {
        assert!(doc.contains(section), "docs/models.md has no {section}");
    }
    // Every model the code has is described, by its name.
    for m in gonio::brdf::models::MODELS {
        assert!(
            doc.contains(&format!("`{}`", m.name())),
            "docs/models.md lacks {}",
            m.name()
        );
        for p in m.params() {
            assert!(
                doc.contains(&format!("`{}`", p.name)),
                "docs/models.md lacks {}'s {}",
                m.name(),
                p.name
            );
        }
    }
    let mut files = Vec::new();
    repo_files(root, &mut files);
    for f in files.into_iter().filter(|f| !f.ends_with("tests/messages.rs")) {
        let t = std::fs::read_to_string(&f).unwrap_or_default();
        for (i, _) in t.match_indices("models.md") {
            assert!(
                t[..i].ends_with("docs/"),
                "{} cites models.md, not docs/models.md",
                f.display()
            );
        }
    }
}

#[test]
fn a_session_file_that_is_not_utf8_is_named_by_its_line_in_every_command() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    for f in ["manifest.toml", "measurements.csv", "raw.csv", "transcript.log"] {
        std::fs::create_dir_all(&s).unwrap();
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("data/sessions/clean")
                .join(f),
            s.join(f),
        )
        .unwrap();
    }
    let m = s.join("measurements.csv");
    let lines = std::fs::read_to_string(&m).unwrap().lines().count();
    let mut bytes = std::fs::read(&m).unwrap();
    bytes.extend_from_slice(b"\xff\n");
    std::fs::write(&m, bytes).unwrap();
    let want = format!("measurements.csv:{}: not UTF-8 text", lines + 1);
    for args in [vec!["report"], vec!["export", "--format", "astm"], vec!["fit"]] {
        let o = Command::new(env!("CARGO_BIN_EXE_gonio"))
            .args(&args)
            .arg(&s)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&want), "{args:?}: {err}");
    }
}

#[test]
fn export_refuses_a_choice_of_fit_for_formats_that_export_every_fit_and_a_baud_of_zero() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean");
    for args in [
        ["--format", "json", "--group", "bogus"],
        ["--format", "astm", "--model", "phong"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_gonio"))
            .arg("export")
            .arg(&golden)
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("merl and explorer"), "{err}");
    }
    let o = Command::new(env!("CARGO_BIN_EXE_gonio"))
        .args(["identify", "--port", "/dev/null", "--baud", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--baud"));
}

#[test]
fn eval_prints_nothing_when_a_row_is_bad() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("g.csv");
    std::fs::write(
        &csv,
        "theta_i_deg,phi_i_deg,theta_o_deg,phi_o_deg\n30,0,30,180\n30,0,nan,180\n",
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_gonio"))
        .args(["eval", "--model", "lambert", "--params", "rho_d=0.5", "--geometry"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stdout.is_empty(), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn an_illuminant_is_read_in_any_case() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("plan.toml");
    std::fs::write(&cfg, "[colorimetry]\nilluminant = \"d65\"\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_gonio"))
        .arg("plan")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
