//! Loading TOML configuration files with errors that name the file, line, column and key.
//!
//! Layer 5 (edge): only the CLI calls it. Every config type denies unknown
//! fields, so a misspelt key is an error here rather than a silent default.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A configuration file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid for its schema.
    #[error("{}:{line}:{column}: {}{message}", path.display(), key.as_deref().map(|k| format!("key `{k}`: ")).unwrap_or_default())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The key the error is about, when it can be told.
        key: Option<String>,
        /// What is wrong.
        message: String,
    },
}

/// Parses `text` (read from `path`) as a `T`.
pub fn parse<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let start = e.span().map_or(0, |s| s.start).min(text.len());
        let before = &text[..start];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = start - line_start + 1;
        let message = e.message().trim().to_string();
        let key = message
            .split('`')
            .nth(1)
            .filter(|_| message.starts_with("unknown field"))
            .map(str::to_string)
            .or_else(|| {
                let this_line = text[line_start..].lines().next().unwrap_or("");
                this_line
                    .split_once('=')
                    .map(|(k, _)| k.trim().trim_matches('"').to_string())
                    .filter(|k| !k.is_empty() && !k.starts_with('['))
            });
        ConfigError::Invalid {
            path: path.to_path_buf(),
            line,
            column,
            key,
            message,
        }
    })
}

/// Reads and parses the file at `path`.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimConfig;

    #[test]
    fn an_unknown_key_is_named_with_its_line() {
        let text = "seed = 3\n[motion]\narm_speed = 20\n";
        let e = parse::<SimConfig>(Path::new("sim.toml"), text).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("sim.toml:3:"), "{s}");
        assert!(s.contains("key `arm_speed`"), "{s}");
    }

    #[test]
    fn a_wrong_type_is_named_with_its_key() {
        let text = "[lamp]\nwarmup_s = \"long\"\n";
        let e = parse::<SimConfig>(Path::new("sim.toml"), text).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("sim.toml:2:"), "{s}");
        assert!(s.contains("key `warmup_s`"), "{s}");
    }

    #[test]
    fn the_shipped_sweep_plan_parses_and_equals_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sweep.toml");
        let cfg: crate::sweep::plan::SweepConfig = load(&path).unwrap();
        assert_eq!(cfg, crate::sweep::plan::SweepConfig::default());
    }

    #[test]
    fn the_shipped_simulator_config_parses_and_equals_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml");
        let cfg: SimConfig = load(&path).unwrap();
        assert_eq!(cfg, SimConfig::default());
    }
}
