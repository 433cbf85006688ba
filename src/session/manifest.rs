//! `manifest.toml`: what the session is, how it was set up, and how far it got.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{SessionError, check_version, io_err};
use crate::sweep::plan::SweepConfig;
use crate::sweep::references::ReferenceSchedule;

/// Format name of the manifest.
pub const FORMAT: &str = "gonio-session";
/// Version written.
pub const VERSION: &str = "1.0";

/// Where a session stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Being measured (or the process died while it was).
    Running,
    /// Stopped before the end; can be resumed.
    Interrupted,
    /// Every planned point is measured.
    Complete,
}

/// One run of the sweep into this session (the first, and each resume).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// When it started (UTC).
    pub started: String,
    /// When it ended, if it ended cleanly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
    /// Points it measured.
    pub measured: usize,
    /// Why it ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_because: Option<String>,
    /// How it reached the instrument (`tcp ADDR`, `serial PATH at N baud`,
    /// `built-in simulator, seed N`); empty in sessions written before runs recorded it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub link: String,
    /// The built-in simulator's settings, when the run was simulated (a
    /// `SimConfig` as TOML: this layer does not know the simulator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<toml::Table>,
    /// The instrument profile of a rig (as TOML), so a resume or replay composes the same one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<toml::Table>,
}

/// The manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// `major.minor`.
    pub version: String,
    /// The software that wrote it.
    pub software: String,
    /// `model version serial` of the instrument.
    pub instrument: String,
    /// How the instrument was reached.
    pub link: String,
    /// The simulator's seed, when the instrument was simulated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Where the session stands.
    pub status: Status,
    /// When it was created (UTC).
    pub created: String,
    /// Points in the plan.
    pub points_planned: usize,
    /// Points in `measurements.csv`.
    pub points_measured: usize,
    /// Every run, oldest first.
    pub runs: Vec<Run>,
    /// The sweep configuration, as used.
    pub config: SweepConfig,
}

impl Manifest {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Manifest, SessionError> {
        if !path.exists() {
            return Err(SessionError::Missing {
                path: path.to_path_buf(),
            });
        }
        let text = super::read_text(path)?;
        let corrupt = |e: toml::de::Error| {
            let line = e
                .span()
                .map_or(1, |s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            SessionError::Corrupt {
                path: path.to_path_buf(),
                line,
                reason: e.message().to_string(),
            }
        };
        // Read once as a table, for the format and version and for which keys
        // the file holds, then as a manifest, whose errors name their line.
        let raw: toml::Table = toml::from_str(&text).map_err(corrupt)?;
        let head = |key: &str| {
            raw.get(key)
                .and_then(toml::Value::as_str)
                .ok_or_else(|| SessionError::Corrupt {
                    path: path.to_path_buf(),
                    line: 1,
                    reason: format!("missing field `{key}`"),
                })
        };
        let format = head("format")?;
        if format != FORMAT {
            return Err(SessionError::Corrupt {
                path: path.to_path_buf(),
                line: 1,
                reason: format!("format is {format:?}, not {FORMAT:?}"),
            });
        }
        check_version(path, FORMAT, head("version")?, 1)?;
        let mut m: Manifest = toml::from_str(&text).map_err(corrupt)?;
        // A session from before `[pipeline]`, its key `rigs`, or `[references]
        // schedule` existed was measured without it.
        let config = raw.get("config").and_then(toml::Value::as_table);
        let pipeline = config.and_then(|c| c.get("pipeline")).and_then(toml::Value::as_table);
        if pipeline.is_none() {
            m.config.pipeline.fetch_during_move = false;
        }
        if !pipeline.is_some_and(|p| p.contains_key("rigs")) {
            m.config.pipeline.rigs = false;
        }
        let references = config.and_then(|c| c.get("references")).and_then(toml::Value::as_table);
        if !references.is_some_and(|r| r.contains_key("schedule")) {
            m.config.references.schedule = ReferenceSchedule::OnDemand;
        }
        Ok(m)
    }

    /// Writes it atomically (temporary file, sync, rename).
    pub fn save(&self, path: &Path) -> Result<(), SessionError> {
        let text = toml::to_string(self).map_err(|e| SessionError::Corrupt {
            path: path.to_path_buf(),
            line: 0,
            reason: e.to_string(),
        })?;
        let tmp = path.with_extension("toml.tmp");
        let write = || -> std::io::Result<()> {
            use std::io::Write;
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, path)
        };
        write().map_err(io_err(path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Manifest::load`'s error for the golden clean session's manifest edited by `edit`.
    fn load_edited(edit: impl Fn(&str) -> String) -> Result<Manifest, SessionError> {
        let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sessions/clean/manifest.toml");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("manifest.toml");
        std::fs::write(&path, edit(&std::fs::read_to_string(golden).unwrap())).unwrap();
        Manifest::load(&path)
    }

    fn corrupt(r: Result<Manifest, SessionError>) -> (usize, String) {
        match r {
            Err(SessionError::Corrupt { line, reason, .. }) => (line, reason),
            other => panic!("not a corrupt manifest: {other:?}"),
        }
    }

    #[test]
    fn a_bad_manifest_is_named_by_line_and_an_old_one_reads_as_it_was_measured() {
        let m = load_edited(str::to_string).unwrap();
        // Recorded before `[pipeline]` and `schedule` existed.
        assert!(!m.config.pipeline.fetch_during_move && !m.config.pipeline.rigs);
        assert_eq!(m.config.references.schedule, ReferenceSchedule::OnDemand);
        let (line, why) = corrupt(load_edited(|t| t.replace("format = \"gonio-session\"\n", "")));
        assert_eq!((line, why.as_str()), (1, "missing field `format`"));
        let (_, why) = corrupt(load_edited(|t| t.replace("\"gonio-session\"", "\"gsp-csv\"")));
        assert!(why.contains("not \"gonio-session\""), "{why}");
        let (line, why) = corrupt(load_edited(|t| t.replace("seed = 3\n", "seed = \"three\"\n")));
        assert_eq!(line, 6, "{why}");
        let (line, _) = corrupt(load_edited(|t| {
            t.replace("points_planned = 36", "points_planned = = 36")
        }));
        assert_eq!(line, 9);
    }
}
