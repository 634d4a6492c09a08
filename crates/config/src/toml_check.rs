//! Reading TOML into a typed model with errors that name the file, the line and the field, and
//! the checks of values the types cannot express. Shared by this crate's configuration and by
//! the simulator's scenario files (`world`).

use std::fmt::Write as _;
use toml::de::{DeTable, DeValue};

/// Why a configuration or scenario file was rejected. Every variant names the file (`origin`)
/// and the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The text is not valid TOML.
    #[error("{origin}:{line}: {message}")]
    Syntax {
        /// File name (or other origin) as given by the caller.
        origin: String,
        /// 1-based line.
        line: usize,
        /// What the TOML parser said.
        message: String,
    },
    /// The TOML does not fit the schema (unknown or missing field, wrong type).
    #[error("{origin}:{line}: {path}: {message}")]
    Schema {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Field path, e.g. `robots[1].route.waypoints[3]`.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A value has the right type but is not acceptable (negative height, bad polygon …).
    #[error("{origin}:{line}: {path}: {message}")]
    Invalid {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Field path.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// One step of a field path.
#[derive(Debug, Clone, Copy)]
pub enum Seg {
    /// A table key.
    Key(&'static str),
    /// An array index.
    Index(usize),
}

/// `base` followed by `more`.
pub fn join(base: &[Seg], more: &[Seg]) -> Vec<Seg> {
    [base, more].concat()
}

/// 1-64 letters, digits, `_` or `-` (usable in zenoh keys and iceoryx2 service names).
pub fn is_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

fn path_string(path: &[Seg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Seg::Index(i) => {
                let _ = write!(out, "[{i}]");
            }
        }
    }
    out
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

/// The result of a value check.
pub type Check = Result<(), ConfigError>;

/// Parses `text` as `T` (errors with line and field path), then runs `check` on it with a
/// [`Checker`] that knows where every field is. `origin` names the text in errors.
pub fn parse_checked<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
    check: impl FnOnce(&Checker<'_>, &T) -> Check,
) -> Result<T, ConfigError> {
    let syntax = |err: toml::de::Error| ConfigError::Syntax {
        origin: origin.to_owned(),
        line: err.span().map_or(1, |s| line_of(text, s.start)),
        message: err.message().trim().to_owned(),
    };
    let spans = DeTable::parse(text).map_err(syntax)?;
    let deserializer = toml::de::Deserializer::parse(text).map_err(syntax)?;
    let value: T = serde_path_to_error::deserialize(deserializer).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        ConfigError::Schema {
            origin: origin.to_owned(),
            line: inner.span().map_or(1, |s| line_of(text, s.start)),
            path,
            message: inner.message().trim().to_owned(),
        }
    })?;
    let checker = Checker {
        text,
        origin,
        root: spans.get_ref(),
    };
    check(&checker, &value)?;
    Ok(value)
}

/// Value checks that report the field's file line.
#[derive(Debug)]
pub struct Checker<'a> {
    text: &'a str,
    origin: &'a str,
    root: &'a DeTable<'a>,
}

impl Checker<'_> {
    /// Line of the deepest element of `path` present in the document.
    pub fn line(&self, path: &[Seg]) -> usize {
        let mut span = 0..0;
        let mut table: Option<&DeTable<'_>> = Some(self.root);
        let mut value: Option<&DeValue<'_>> = None;
        for seg in path {
            let next = match (seg, table, value) {
                (Seg::Key(k), Some(t), _) => t.get(*k),
                (Seg::Index(i), _, Some(DeValue::Array(a))) => a.get(*i),
                _ => None,
            };
            let Some(next) = next else { break };
            span = next.span();
            value = Some(next.get_ref());
            table = next.get_ref().as_table();
        }
        line_of(self.text, span.start)
    }

    /// Rejects the field at `path`.
    pub fn fail(&self, path: &[Seg], message: impl Into<String>) -> Check {
        Err(ConfigError::Invalid {
            origin: self.origin.to_owned(),
            line: self.line(path),
            path: path_string(path),
            message: message.into(),
        })
    }

    /// `lo <= value <= hi` and finite; `what` describes the range in the error.
    pub fn finite_in(&self, path: &[Seg], value: f64, lo: f64, hi: f64, what: &str) -> Check {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            self.fail(path, format!("{value} is out of range: {what}"))
        }
    }

    /// Finite and `> 0`.
    pub fn positive(&self, path: &[Seg], value: f64) -> Check {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            self.fail(path, format!("{value} must be a finite number > 0"))
        }
    }

    /// `value` in `lo..=hi`.
    pub fn count_in(&self, path: &[Seg], value: u32, lo: u32, hi: u32) -> Check {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            self.fail(path, format!("{value}: need {lo}..={hi}"))
        }
    }

    /// A power of two in `lo..=hi`.
    pub fn power_of_two_in(&self, path: &[Seg], value: u32, lo: u32, hi: u32) -> Check {
        if value.is_power_of_two() && (lo..=hi).contains(&value) {
            Ok(())
        } else {
            self.fail(path, format!("{value}: need a power of two in {lo}..={hi}"))
        }
    }

    /// A valid id (see [`is_id`]).
    pub fn id(&self, path: &[Seg], id: &str) -> Check {
        if is_id(id) {
            Ok(())
        } else {
            self.fail(
                path,
                format!("'{id}' is not a valid id: 1-64 letters, digits, '_' or '-'"),
            )
        }
    }
}
