//! One typed spec per service kind (issue 31): the command line parses it (clap derive on the
//! spec itself), the supervisor builds it and turns it into that command line
//! ([`ServiceSpec::to_args`]), so the two cannot drift apart. The shared parts (the service's
//! files, its zenoh endpoints, its robot) are declared once and flattened into each kind.
//!
//! Adding an option to a service: the field here (its doc comment is its `--help`), its use in
//! the service, its report line. [`ServiceSpec::to_args`] writes every field in `--help`'s
//! order, with clap's own flag for it (a list: the flag once per value; `None`: left out;
//! `true`: the bare flag); a field clap does not know is an error there, and the round-trip
//! test of every kind checks the rest.

use crate::error::{FileOp, OnFile, Result};
use crate::ranger_report::CalibrationSource;
use crate::report_dir::ReportDir;
use clap::Args;
use config::Pacing;
use serde::Serialize;
use std::path::PathBuf;
use transport::{ZenohConfig, ZenohSetup};

/// zenoh options shared by the services.
#[derive(Debug, Clone, PartialEq, Default, Args, Serialize)]
pub struct ZenohSpec {
    /// zenoh mode: peer, client or router.
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// Endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447; port 0 picks a free port
    /// (written to the ready mark).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Endpoint to connect to (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// A zenoh JSON5 config file instead of --mode/--listen/--connect (deploy/zenoh/).
    /// TLS and access control are set in the file then: --tls-dir, --tls-name and --acl are
    /// an error beside it (they used to be dropped silently).
    #[arg(long, conflicts_with_all = ["listen", "connect", "tls_dir", "tls_name", "acl"])]
    pub zenoh_config: Option<PathBuf>,
    /// TLS with mutual authentication: the folder `omnirange certs` wrote (ca.pem, NAME.pem,
    /// NAME.key); endpoints are then `tls/…`.
    #[arg(long, requires = "tls_name")]
    pub tls_dir: Option<PathBuf>,
    /// This service's certificate name in --tls-dir (its common name in the access rules).
    #[arg(long, requires = "tls_dir")]
    pub tls_name: Option<String>,
    /// zenoh access control (JSON, `acl.json` from `omnirange certs`); needs --tls-dir.
    #[arg(long, requires = "tls_dir")]
    pub acl: Option<PathBuf>,
}

impl ZenohSpec {
    /// A peer with no endpoints yet (the supervisor adds them when it starts the service).
    pub fn peer() -> Self {
        Self {
            mode: "peer".into(),
            ..Self::default()
        }
    }

    /// The session's setup: the config file, or the endpoints and the TLS files.
    pub fn setup(&self) -> Result<ZenohSetup> {
        let security = match (&self.tls_dir, &self.tls_name) {
            (Some(dir), Some(name)) => Some(transport::Security {
                ca_pem: dir.join("ca.pem"),
                cert_pem: dir.join(format!("{name}.pem")),
                key_pem: dir.join(format!("{name}.key")),
                access_control_json: self
                    .acl
                    .as_ref()
                    .map(|p| std::fs::read_to_string(p).on_file(FileOp::Read, p))
                    .transpose()?,
            }),
            _ => None,
        };
        Ok(match &self.zenoh_config {
            Some(path) => ZenohSetup::File(path.clone()),
            None => ZenohSetup::Endpoints(ZenohConfig {
                mode: self.mode.clone(),
                listen: self.listen.clone(),
                connect: self.connect.clone(),
                security,
            }),
        })
    }
}

/// Options every service shares: where its configuration comes from and where its files go.
#[derive(Debug, Clone, PartialEq, Default, Args, Serialize)]
pub struct CommonSpec {
    /// Scenario file (TOML, scenarios/): a fleet configuration plus a simulated world and routes.
    #[arg(long, required_unless_present = "config")]
    pub scenario: Option<PathBuf>,
    /// Fleet configuration file (TOML, no world; deploy/fleet.toml): fleet settings,
    /// rangefinder parameters, robot rigs. Not for `sim`, which needs a world.
    #[arg(long, conflicts_with = "scenario")]
    pub config: Option<PathBuf>,
    /// Folder for the status, report and ready files.
    #[arg(long, default_value = "run")]
    pub run_dir: PathBuf,
    /// Instance name (file stem of those files); default: the subcommand and robot id.
    #[arg(long)]
    pub name: Option<String>,
    /// Override the scenario's `fleet.pacing`: lock_step or real_time.
    #[arg(long, value_parser = parse_pacing)]
    pub pacing: Option<Pacing>,
    /// Override the scenario's `run.frame_rate_hz`.
    #[arg(long)]
    pub frame_rate_hz: Option<f64>,
}

/// `lock_step` or `real_time` (the names [`Pacing`] serialises to).
pub fn parse_pacing(text: &str) -> Result<Pacing, String> {
    match text {
        "lock_step" => Ok(Pacing::LockStep),
        "real_time" => Ok(Pacing::RealTime),
        other => Err(format!("'{other}': expected lock_step or real_time")),
    }
}

impl CommonSpec {
    /// The service's report files: `run_dir/<name or default>.*`.
    pub fn report(&self, default: String) -> Result<ReportDir> {
        std::fs::create_dir_all(&self.run_dir).on_file(FileOp::Create, &self.run_dir)?;
        Ok(ReportDir {
            dir: self.run_dir.clone(),
            name: self.name.clone().unwrap_or(default),
        })
    }

    /// The service's state folder: `state_dir`, or `run_dir/state`.
    pub fn state_dir_or_default(&self, state_dir: Option<&PathBuf>) -> PathBuf {
        state_dir.cloned().unwrap_or_else(|| self.run_dir.join("state"))
    }
}

/// The robot a service is for, and its host's iceoryx2 settings.
#[derive(Debug, Clone, PartialEq, Default, Args, Serialize)]
pub struct RobotSpec {
    /// The robot's id in the configuration (or scenario).
    #[arg(long)]
    pub robot: String,
    /// iceoryx2 file prefix (letters, digits, `_`), shared by the services of one host.
    #[arg(long, default_value = "omnirange_")]
    pub iox_prefix: String,
    /// iceoryx2 configuration file (TOML, deploy/iceoryx2/); --iox-prefix overrides its prefix.
    #[arg(long)]
    pub iox_config: Option<PathBuf>,
}

/// `omnirange sim`: one robot's simulator driver.
#[derive(Debug, Clone, PartialEq, Args, Serialize)]
pub struct SimSpec {
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub robot: RobotSpec,
    /// Seconds to wait for the consumer (and for each acknowledgement in lock step).
    #[arg(long, default_value_t = 120.0)]
    pub consumer_timeout_s: f64,
    /// Start only once this file exists (`omnirange run` starts every robot together).
    #[arg(long)]
    pub start_gate: Option<PathBuf>,
    /// Start at this frame of the route (a restarted driver goes on where it stopped).
    #[arg(long, default_value_t = 0)]
    pub first_frame: u64,
}

/// `omnirange trainer`: a laser robot's trainer.
#[derive(Debug, Clone, PartialEq, Args, Serialize)]
pub struct TrainerSpec {
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub zenoh: ZenohSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub robot: RobotSpec,
    /// Where the trainer keeps its model and calibration across restarts, and its outbox
    /// (default: RUN_DIR/state); a restarted trainer goes on from `trainer-<id>.json` there
    /// and sends `outbox-<id>.log` again first.
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
}

/// `omnirange ranger`: a camera robot's rangefinder.
#[derive(Debug, Clone, PartialEq, Args, Serialize)]
pub struct RangerSpec {
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub zenoh: ZenohSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub robot: RobotSpec,
    /// `published` (the trainer's, for the same camera model) or `intrinsic` (this camera's
    /// own mirror model).
    #[arg(long, value_enum, default_value = "published")]
    pub calibration: CalibrationSource,
    /// Where the robot's outbox lives (default: RUN_DIR/state): every scan is written there
    /// before it is sent, and a restarted ranger sends `outbox-<id>.log` again first.
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
}

/// `omnirange aggregator`: the fleet's map.
#[derive(Debug, Clone, PartialEq, Args, Serialize)]
pub struct AggregatorSpec {
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub zenoh: ZenohSpec,
    /// Map output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Unused (accepted so that every service takes the same options).
    #[arg(long, hide = true)]
    pub iox_prefix: Option<String>,
}

/// `omnirange record`: the observer (an MCAP recording, a live Foxglove view).
#[derive(Debug, Clone, PartialEq, Args, Serialize)]
pub struct RecordSpec {
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonSpec,
    #[command(flatten)]
    #[serde(flatten)]
    pub zenoh: ZenohSpec,
    /// The MCAP file to write (raw channels of every message, plus Foxglove schemas).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Serve a live Foxglove WebSocket view on HOST:PORT (port 0: any free port, written to
    /// the report).
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Unused (accepted so that every service takes the same options).
    #[arg(long, hide = true)]
    pub iox_prefix: Option<String>,
}

/// One service of any kind, as the supervisor starts it.
#[derive(Debug, Clone, PartialEq)]
pub enum ServiceSpec {
    /// `omnirange sim`.
    Sim(SimSpec),
    /// `omnirange trainer`.
    Trainer(TrainerSpec),
    /// `omnirange ranger`.
    Ranger(RangerSpec),
    /// `omnirange aggregator`.
    Aggregator(AggregatorSpec),
    /// `omnirange record`.
    Record(RecordSpec),
}

impl ServiceSpec {
    /// Its `omnirange` subcommand.
    pub fn subcommand(&self) -> &'static str {
        match self {
            Self::Sim(_) => "sim",
            Self::Trainer(_) => "trainer",
            Self::Ranger(_) => "ranger",
            Self::Aggregator(_) => "aggregator",
            Self::Record(_) => "record",
        }
    }

    /// The shared part.
    pub fn common_mut(&mut self) -> &mut CommonSpec {
        match self {
            Self::Sim(s) => &mut s.common,
            Self::Trainer(s) => &mut s.common,
            Self::Ranger(s) => &mut s.common,
            Self::Aggregator(s) => &mut s.common,
            Self::Record(s) => &mut s.common,
        }
    }

    /// Its zenoh options (`None`: the simulator driver, which has no zenoh session).
    pub fn zenoh_mut(&mut self) -> Option<&mut ZenohSpec> {
        match self {
            Self::Sim(_) => None,
            Self::Trainer(s) => Some(&mut s.zenoh),
            Self::Ranger(s) => Some(&mut s.zenoh),
            Self::Aggregator(s) => Some(&mut s.zenoh),
            Self::Record(s) => Some(&mut s.zenoh),
        }
    }

    /// The command line that parses back into this spec: the subcommand, then every field in
    /// the order `--help` lists them.
    pub fn to_args(&self) -> Result<Vec<String>, SpecError> {
        let sub = self.subcommand();
        match self {
            Self::Sim(s) => args_of(sub, s),
            Self::Trainer(s) => args_of(sub, s),
            Self::Ranger(s) => args_of(sub, s),
            Self::Aggregator(s) => args_of(sub, s),
            Self::Record(s) => args_of(sub, s),
        }
    }
}

/// `sub`, then each of `spec`'s fields as clap spells it, in clap's order; a field clap does
/// not know (or one it knows that the spec does not write) is an error, not a silent drop.
fn args_of<T: Args + Serialize>(sub: &'static str, spec: &T) -> Result<Vec<String>, SpecError> {
    let value = serde_json::to_value(spec).map_err(|source| SpecError::Serialize { sub, source })?;
    let serde_json::Value::Object(mut fields) = value else {
        return Err(SpecError::NotAStruct { sub });
    };
    let command = T::augment_args(clap::Command::new(sub));
    let mut args = vec![sub.to_owned()];
    for arg in command.get_arguments() {
        let id = arg.get_id().as_str();
        let value = fields.remove(id).ok_or_else(|| SpecError::Unwritten {
            sub,
            flag: id.replace('_', "-"),
        })?;
        let flag = match arg.get_long() {
            Some(long) => format!("--{long}"),
            None => return Err(SpecError::NoLongFlag { sub, id: id.to_owned() }),
        };
        if !push_field(&mut args, &flag, &value) {
            return Err(SpecError::Nested { sub, flag });
        }
    }
    if let Some(extra) = fields.keys().next() {
        return Err(SpecError::NotAnOption { sub, id: extra.clone() });
    }
    Ok(args)
}

/// Why a spec does not turn into a command line (a spec and its parser out of step).
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The spec does not serialise.
    #[error("{sub}: writing a service spec: {source}")]
    Serialize {
        /// The subcommand.
        sub: &'static str,
        /// serde's error.
        #[source]
        source: serde_json::Error,
    },
    /// The spec is not a struct.
    #[error("{sub}: a service spec is not a struct")]
    NotAStruct {
        /// The subcommand.
        sub: &'static str,
    },
    /// The parser knows an option the spec does not write.
    #[error("{sub}: the spec writes no field for --{flag}")]
    Unwritten {
        /// The subcommand.
        sub: &'static str,
        /// The option.
        flag: String,
    },
    /// A field has no long flag.
    #[error("{sub}: field {id} has no long flag")]
    NoLongFlag {
        /// The subcommand.
        sub: &'static str,
        /// The field.
        id: String,
    },
    /// The spec writes a field the parser does not know.
    #[error("{sub}: field {id} is not a command-line option")]
    NotAnOption {
        /// The subcommand.
        sub: &'static str,
        /// The field.
        id: String,
    },
    /// A field is a nested table.
    #[error("{sub} {flag}: a nested table is not a command-line value (flatten it)")]
    Nested {
        /// The subcommand.
        sub: &'static str,
        /// The option.
        flag: String,
    },
}

/// Pushes `flag` and `value` (each element of an array as its own `flag value`); `false` for a
/// nested table, which is no command-line value.
fn push_field(args: &mut Vec<String>, flag: &str, value: &serde_json::Value) -> bool {
    use serde_json::Value;
    match value {
        Value::Null | Value::Bool(false) => {}
        Value::Bool(true) => args.push(flag.to_owned()),
        Value::String(s) => args.extend([flag.to_owned(), s.clone()]),
        Value::Number(n) => args.extend([flag.to_owned(), n.to_string()]),
        Value::Array(values) => {
            return values.iter().all(|v| push_field(args, flag, v));
        }
        Value::Object(_) => return false,
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// A command line of one spec, as the CLI's subcommand parses it.
    #[derive(Debug, Parser)]
    struct Line<T: Args> {
        #[command(flatten)]
        spec: T,
    }

    fn common() -> CommonSpec {
        CommonSpec {
            scenario: Some("scenarios/fleet.toml".into()),
            config: None,
            run_dir: "out/run".into(),
            name: Some("ranger-r1".into()),
            pacing: Some(Pacing::RealTime),
            frame_rate_hz: Some(2.5),
        }
    }

    fn zenoh() -> ZenohSpec {
        ZenohSpec {
            mode: "client".into(),
            listen: vec!["tcp/127.0.0.1:0".into(), "tcp/0.0.0.0:7447".into()],
            connect: vec!["tcp/127.0.0.1:7000".into()],
            zenoh_config: None,
            tls_dir: Some("certs".into()),
            tls_name: Some("ranger-r1".into()),
            acl: Some("certs/acl.json".into()),
        }
    }

    fn robot() -> RobotSpec {
        RobotSpec {
            robot: "r1".into(),
            iox_prefix: "test_7".into(),
            iox_config: Some("deploy/iceoryx2/robot.toml".into()),
        }
    }

    /// spec → arguments → parse → the same spec.
    fn round_trip<T: Args + Clone + PartialEq + std::fmt::Debug>(spec: T, wrap: fn(T) -> ServiceSpec) {
        let args = wrap(spec.clone()).to_args().expect("arguments");
        let parsed = Line::<T>::try_parse_from(&args).unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"));
        assert_eq!(parsed.spec, spec, "{args:?}");
    }

    #[test]
    fn every_kind_parses_back_from_its_arguments_into_the_same_spec() {
        round_trip(
            SimSpec {
                common: common(),
                robot: robot(),
                consumer_timeout_s: 7.5,
                start_gate: Some("out/run/start".into()),
                first_frame: 42,
            },
            ServiceSpec::Sim,
        );
        round_trip(
            TrainerSpec {
                common: common(),
                zenoh: zenoh(),
                robot: robot(),
                state_dir: Some("out/state".into()),
            },
            ServiceSpec::Trainer,
        );
        round_trip(
            RangerSpec {
                common: CommonSpec {
                    scenario: None,
                    config: Some("deploy/fleet.toml".into()),
                    ..common()
                },
                zenoh: ZenohSpec {
                    zenoh_config: Some("deploy/zenoh/robot.json5".into()),
                    listen: vec![],
                    connect: vec![],
                    tls_dir: None,
                    tls_name: None,
                    acl: None,
                    ..zenoh()
                },
                robot: robot(),
                calibration: CalibrationSource::Intrinsic,
                state_dir: Some("out/state".into()),
            },
            ServiceSpec::Ranger,
        );
        round_trip(
            AggregatorSpec {
                common: common(),
                zenoh: zenoh(),
                out: "out".into(),
                iox_prefix: Some("test_7".into()),
            },
            ServiceSpec::Aggregator,
        );
        round_trip(
            RecordSpec {
                common: common(),
                zenoh: zenoh(),
                out: Some("out/run.mcap".into()),
                foxglove: Some("127.0.0.1:0".into()),
                iox_prefix: None,
            },
            ServiceSpec::Record,
        );
    }

    #[test]
    fn a_spec_the_parser_would_refuse_is_refused_by_the_parser_not_dropped() {
        // A config file beside endpoints conflicts: written out, the parser says so.
        let spec = ServiceSpec::Aggregator(AggregatorSpec {
            common: common(),
            zenoh: ZenohSpec {
                zenoh_config: Some("router.json5".into()),
                ..zenoh()
            },
            out: "out".into(),
            iox_prefix: None,
        });
        let args = spec.to_args().expect("arguments");
        assert!(Line::<AggregatorSpec>::try_parse_from(&args).is_err(), "{args:?}");
    }
}
