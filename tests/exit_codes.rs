//! The README's exit-code table, cause by cause: each row names a case run here,
//! and each case must exit as the row says.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn gonio() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gonio"))
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions").join(name)
}

/// A copy of the golden `clean` session in `tmp`.
fn clean_copy(tmp: &Path) -> PathBuf {
    let to = tmp.join("clean");
    std::fs::create_dir_all(&to).unwrap();
    for f in ["manifest.toml", "measurements.csv", "raw.csv", "transcript.log"] {
        std::fs::copy(golden("clean").join(f), to.join(f)).unwrap();
    }
    to
}

fn code(c: &mut Command) -> i32 {
    c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null());
    c.status().unwrap().code().unwrap_or(-1)
}

/// Runs the case of the README row `cause` in `tmp`; its exit code.
fn case(cause: &str, tmp: &Path) -> i32 {
    match cause {
        "the command did what it was asked" => code(gonio().arg("plan")),
        "a sweep stopped on request (Ctrl-C); the session resumes" => {
            let meas = tmp.join("s/measurements.csv");
            let mut child = gonio()
                .args(["sweep", "--out"])
                .arg(tmp.join("s"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            while std::fs::read_to_string(&meas).map_or(0, |t| t.lines().count()) < 40 {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            Command::new("kill")
                .args(["-INT", &child.id().to_string()])
                .status()
                .unwrap();
            child.wait().unwrap().code().unwrap_or(-1)
        }
        "a replay departed from its recording" => {
            let s = clean_copy(tmp);
            let t = s.join("transcript.log");
            let text = std::fs::read_to_string(&t).unwrap();
            std::fs::write(
                &t,
                text.replacen("GSP-SIM 1.0.0 SN0001:68", "GSP-SIM 1.0.0 SN0002:6B", 1),
            )
            .unwrap();
            code(gonio().arg("replay").arg(&s).arg("--out").arg(tmp.join("r")))
        }
        "an option or value outside its domain (`--tcp foo`, `--population 0`)" => {
            let a = code(gonio().args(["sweep", "--tcp", "foo"]));
            let b = code(gonio().args(["fit", "--population", "0"]).arg(golden("clean")));
            if a == b { a } else { -a }
        }
        "a configuration file with an error (named by file, line and key)" => {
            let cfg = tmp.join("plan.toml");
            std::fs::write(&cfg, "[exposure]\nint_ms = -5\n").unwrap();
            code(gonio().arg("plan").arg("--config").arg(&cfg))
        }
        "a session file that is corrupt (named by file and line), not UTF-8, or missing" => {
            let s = clean_copy(tmp);
            let t = s.join("transcript.log");
            let mut bytes = std::fs::read(&t).unwrap();
            bytes.extend_from_slice(b"\xff\xfe\n");
            std::fs::write(&t, bytes).unwrap();
            let a = code(gonio().arg("replay").arg(&s).arg("--out").arg(tmp.join("r")));
            std::fs::remove_file(s.join("raw.csv")).unwrap();
            let b = code(gonio().arg("replay").arg(&s).arg("--out").arg(tmp.join("r2")));
            if a == b { a } else { -a }
        }
        "an input to `gonio fit` that does not parse as its format (named by file and line; a MERL table by header field or byte offset)" =>
        {
            let alta = tmp.join("bad.dat");
            std::fs::write(&alta, "#DIM 3 1\n#PARAM_IN ISOTROPIC_TL_TV_PROJ_DPHI\n0.2 0.1\n").unwrap();
            let merl = tmp.join("bad.binary");
            std::fs::write(&merl, [0u8; 12]).unwrap();
            let (a, b) = (code(gonio().arg("fit").arg(&alta)), code(gonio().arg("fit").arg(&merl)));
            if a == b { a } else { -a }
        }
        "a session in use by another gonio process" => {
            let s = tmp.join("busy");
            std::fs::create_dir_all(&s).unwrap();
            let _held = gonio::session::lock::SessionLock::acquire(&s).unwrap();
            code(gonio().arg("sweep").arg("--out").arg(&s))
        }
        "an output directory that cannot be made" => {
            let s = clean_copy(tmp);
            let codes = [
                code(gonio().args(["sweep", "--out", "/dev/null/s"])),
                code(gonio().args(["fit", "--out", "/dev/null/f"]).arg(golden("clean"))),
                code(gonio().args(["report", "--out", "/dev/null/r"]).arg(&s)),
            ];
            if codes.iter().all(|c| *c == codes[0]) {
                codes[0]
            } else {
                -1
            }
        }
        "an instrument that cannot be reached, fails or vanishes (finished rows are on disk; the session resumes)" => {
            code(
                gonio()
                    .args(["sweep", "--port", "/dev/gonio-no-such-port", "--out"])
                    .arg(tmp.join("p")),
            )
        }
        "a file or standard output that cannot be written (a full disk)" => {
            let full = std::fs::File::create("/dev/full").unwrap();
            gonio()
                .arg("plan")
                .stdout(full)
                .stderr(Stdio::null())
                .status()
                .unwrap()
                .code()
                .unwrap_or(-1)
        }
        other => panic!("README row {other:?} has no case here"),
    }
}

#[test]
fn every_cause_in_the_readme_exit_code_table_exits_with_its_code() {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let rows: Vec<(i32, String)> = readme
        .lines()
        .skip_while(|l| !l.starts_with("| code | cause |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            (cells[0].parse().unwrap(), cells[1].to_string())
        })
        .collect();
    assert!(rows.len() >= 8, "the table: {rows:?}");
    for code in 0..=3 {
        assert!(rows.iter().any(|(c, _)| *c == code), "no cause for exit {code}");
    }
    for (want, cause) in &rows {
        let tmp = tempfile::tempdir().unwrap();
        assert_eq!(case(cause, tmp.path()), *want, "{cause}");
    }
}
