//! `gonio replay SESSION --reprocess`: recompute β, f_r and colour from `raw.csv`, without the instrument.
//!
//! Each row's sample scan, dark and white come from `raw.csv` (by the ids the
//! row names; a white's dark is the latest dark at its integration time
//! before it, as the runner chose it); the colorimetry and white calibration
//! come from `--config` (default: the session's own). Everything else in
//! the row — flags, times, angles — stays as measured.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

use super::{UsageError, sweep_config};
use crate::color::Weights;
use crate::session::manifest::Manifest;
use crate::session::{MANIFEST, MEASUREMENTS, RAW, SessionError, io_err, measurements, raw};
use crate::sweep::event::{RawScan, ScanKind};
use crate::sweep::reduce::{self, WhiteRef};

pub(super) fn run(session: &Path, out: Option<&Path>, config: Option<&Path>) -> Result<()> {
    let mut manifest = Manifest::load(&session.join(MANIFEST))?;
    let settings = match config {
        Some(p) => sweep_config(Some(p))?,
        None => manifest.config.clone(),
    };
    let scans = raw::read_all(&session.join(RAW))?;
    let mpath = session.join(MEASUREMENTS);
    let (meta, rows) = measurements::read_refs(&mpath)?;
    let by_id: HashMap<(u64, bool), &RawScan> = scans.iter().map(|s| ((s.id, s.kind == ScanKind::Sample), s)).collect();
    let missing = |what: &str, id: u64, seq: u64| -> anyhow::Error {
        SessionError::Corrupt {
            path: session.join(RAW),
            line: 0,
            reason: format!("row {seq} of {MEASUREMENTS} names {what} {id}, which {RAW} does not have"),
        }
        .into()
    };
    let weights = Weights::new(settings.colorimetry);
    let mut text = String::new();
    for (k, v) in &meta {
        let v = match k.as_str() {
            "colorimetry" => format!("{}, CIE 15 summation at 10 nm", settings.colorimetry),
            "white_standard" => format!(
                "pressed PTFE, beta_w {} at 380 nm to {} at 780 nm, angular term {}",
                settings.white.beta_380, settings.white.beta_780, settings.white.angular
            ),
            _ => v.clone(),
        };
        text.push_str(&format!("# {k}: {v}\n"));
    }
    text.push_str(&format!("# reprocessed_from: {}\n", session.display()));
    text.push_str(&measurements::columns().join(","));
    text.push('\n');
    for r in &rows {
        let sample = by_id
            .get(&(r.seq, true))
            .ok_or_else(|| missing("sample", r.seq, r.seq))?;
        let dark = by_id
            .get(&(r.dark_id, false))
            .ok_or_else(|| missing("dark", r.dark_id, r.seq))?;
        let white = by_id
            .get(&(r.white_id, false))
            .ok_or_else(|| missing("white", r.white_id, r.seq))?;
        let white_dark = scans
            .iter()
            .filter(|s| s.kind == ScanKind::Dark && s.int_ms == white.int_ms && s.id < white.id)
            .max_by_key(|s| s.id)
            .ok_or_else(|| missing("a dark for white", r.white_id, r.seq))?;
        let wref = WhiteRef {
            id: white.id,
            white: (*white).clone(),
            dark: white_dark.clone(),
        };
        let m = reduce::measurement(
            r.seq,
            r.orientation,
            sample,
            dark,
            &wref,
            &settings.white,
            &weights,
            r.flags.clone(),
        );
        text.push_str(&measurements::row(&m, &r.timestamp));
    }
    let out: PathBuf = out.map(Path::to_path_buf).unwrap_or_else(|| {
        let mut name = session.file_name().unwrap_or_default().to_os_string();
        name.push(".reprocessed");
        session.with_file_name(name)
    });
    if out.join(MANIFEST).exists() {
        bail!(UsageError(format!(
            "{} already holds a session; choose another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(&out).map_err(|e| UsageError(format!("cannot create {}: {e}", out.display())))?;
    let target = out.join(MEASUREMENTS);
    std::fs::write(&target, text).map_err(io_err(&target))?;
    let raw_out = out.join(RAW);
    std::fs::copy(session.join(RAW), &raw_out).map_err(io_err(&raw_out))?;
    manifest.config.colorimetry = settings.colorimetry;
    manifest.config.white = settings.white;
    manifest.save(&out.join(MANIFEST))?;
    outln!(
        "re-processed {} rows of {} with {}; session in {}",
        rows.len(),
        session.display(),
        settings.colorimetry,
        out.display()
    );
    Ok(())
}
