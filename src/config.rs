//! Loading TOML configuration files with errors that name the file, line, column and key.
//!
//! Layer 5 (edge): only the CLI calls it. Every config type denies unknown
//! fields, so a misspelt key is an error here rather than a silent default,
//! and is checked against the domain of every value once parsed
//! ([`Validate`]), so a value out of its domain is an error naming its line too.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::domain::{OutOfDomain, Validate};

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

/// Parses `text` (read from `path`) as a `T` and checks every value against its domain.
pub fn parse<T: DeserializeOwned + Validate>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|e| {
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
                // The key as written, dotted with the table it is under.
                let table = before
                    .lines()
                    .rev()
                    .map(str::trim)
                    .find(|l| l.starts_with('['))
                    .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
                this_line
                    .split_once('=')
                    .map(|(k, _)| k.trim().trim_matches('"').to_string())
                    .filter(|k| !k.is_empty() && !k.starts_with('['))
                    .map(|k| table.map_or(k.clone(), |t| format!("{t}.{k}")))
            });
        ConfigError::Invalid {
            path: path.to_path_buf(),
            line,
            column,
            key,
            message,
        }
    })?;
    value.validate().map_err(|e| out_of_domain(path, text, e))?;
    Ok(value)
}

/// The error for a value out of its domain, at the line of its key (or of its
/// table, when the key is not in the file and a value it depends on is).
fn out_of_domain(path: &Path, text: &str, e: OutOfDomain) -> ConfigError {
    let (line, column) = locate(text, &e.key).unwrap_or((1, 1));
    ConfigError::Invalid {
        path: path.to_path_buf(),
        line,
        column,
        key: Some(e.key),
        message: e.reason,
    }
}

/// The 1-based line and column where dotted `key` is set in TOML `text`: a
/// `key = …` line under its table, or the line setting an inline table or
/// array that holds it; failing those, the header of its nearest table.
fn locate(text: &str, key: &str) -> Option<(usize, usize)> {
    let within = |outer: &str| key == outer || key.starts_with(&format!("{outer}."));
    let mut table = String::new();
    let mut header = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim_start();
        let column = raw.len() - line.len() + 1;
        if line.starts_with('[') {
            let name = line.trim_start_matches('[');
            table = name.split(']').next().unwrap_or("").trim().to_string();
            if within(&table) {
                header = Some((n + 1, column));
            }
            continue;
        }
        let Some((k, _)) = line.split_once('=') else {
            continue;
        };
        let k = k.trim().trim_matches('"');
        if k.is_empty() || k.starts_with('#') {
            continue;
        }
        let full = if table.is_empty() {
            k.to_string()
        } else {
            format!("{table}.{k}")
        };
        if within(&full) {
            return Some((n + 1, column));
        }
    }
    header
}

/// Reads and parses the file at `path`, and checks every value against its domain.
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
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
    fn a_wrong_type_is_named_with_its_dotted_key() {
        let text = "[lamp]\nwarmup_s = \"long\"\n";
        let e = parse::<SimConfig>(Path::new("sim.toml"), text).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("sim.toml:2:"), "{s}");
        assert!(s.contains("key `lamp.warmup_s`"), "{s}");
    }

    #[test]
    fn a_value_out_of_its_domain_is_named_with_its_line_and_dotted_key() {
        let text = "seed = 3\n\n[faults]\n# per opportunity\ngarble = 1.5\n";
        let s = parse::<SimConfig>(Path::new("sim.toml"), text).unwrap_err().to_string();
        assert!(s.starts_with("sim.toml:5:1: key `faults.garble`: "), "{s}");
        assert!(s.contains("[0, 1]") && s.contains("1.5"), "{s}");
    }

    #[test]
    fn keys_are_found_under_their_table_in_inline_tables_and_as_dotted_keys() {
        let text = "a = 1\n[geometry]\n  view_deg = { start = 0, stop = 1, step = 0 }\n[timing]\nx.y = 2\n";
        assert_eq!(locate(text, "a"), Some((1, 1)));
        assert_eq!(locate(text, "geometry.view_deg.step"), Some((3, 3)));
        assert_eq!(locate(text, "timing.x.y"), Some((5, 1)));
        assert_eq!(locate(text, "timing.readout_ms"), Some((4, 1)));
        assert_eq!(locate(text, "lamp.flicker"), None);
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
