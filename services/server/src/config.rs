//! The server's configuration: parsed from flags and environment by the binary, validated here
//! with every error reported at once.

use std::{net::SocketAddr, path::PathBuf, time::Duration};

use serde::{Deserialize, Serialize};

use crate::limits::Limits;

/// Which robot the server drives.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum RobotSpec {
    /// The embedded simulated arm (the default; no robot needed).
    Sim,
    /// A Kinova arm through its Kortex TCP API.
    Kortex {
        /// Host name or address.
        host: String,
        /// TCP port (10000 by default).
        port: u16,
    },
}

impl RobotSpec {
    /// The spec as the operator writes it: `sim` or `kortex://HOST:PORT`.
    pub fn to_uri(&self) -> String {
        match self {
            Self::Sim => "sim".to_owned(),
            Self::Kortex { host, port } => format!("kortex://{host}:{port}"),
        }
    }
}

/// The Kortex API's TCP port.
pub const KORTEX_DEFAULT_PORT: u16 = 10000;

/// Parses `sim` or `kortex://HOST[:PORT]`.
pub fn parse_robot(text: &str) -> Result<RobotSpec, String> {
    if text == "sim" {
        return Ok(RobotSpec::Sim);
    }
    let Some(rest) = text.strip_prefix("kortex://") else {
        return Err(format!(
            "robot {text:?}: expected `sim` or `kortex://HOST[:PORT]`"
        ));
    };
    // `[v6addr]:port`, `host:port` or `host`.
    let (host, port_text) = if let Some(after) = rest.strip_prefix('[') {
        let Some((h, tail)) = after.split_once(']') else {
            return Err(format!("robot {text:?}: unclosed [ in host"));
        };
        (h, tail.strip_prefix(':'))
    } else {
        match rest.split_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (rest, None),
        }
    };
    let port = match port_text {
        None => KORTEX_DEFAULT_PORT,
        Some(p) => match p.parse::<u16>() {
            Ok(port) if port > 0 => port,
            _ => return Err(format!("robot {text:?}: port {p:?} must be in 1..=65535")),
        },
    };
    if host.is_empty() || host.contains('/') {
        return Err(format!("robot {text:?}: missing or malformed host"));
    }
    Ok(RobotSpec::Kortex {
        host: host.to_owned(),
        port,
    })
}

/// The configuration as the operator typed it (flags or environment), before validation.
#[derive(Debug, Clone, Default)]
pub struct RawConfig {
    /// `--listen` / `HOLOPLAN_LISTEN`.
    pub listen: String,
    /// `--sessions-dir` / `HOLOPLAN_SESSIONS_DIR`.
    pub sessions_dir: String,
    /// `--robot` / `HOLOPLAN_ROBOT`.
    pub robot: String,
    /// `HOLOPLAN_TOKEN`: the operator token (robot-moving RPCs need it when set).
    pub token: Option<String>,
    /// `--token-file`: a file holding the operator token (first line).
    pub token_file: Option<String>,
    /// `--insecure`: allow a non-loopback address without a token.
    pub insecure: bool,
}

/// The validated configuration. It serializes into each recording's metadata (fields that do
/// not change any response are skipped) and deserializes back from it for a replay.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Config {
    /// Where to listen (used by the binary to bind; `run` takes a bound listener). Not recorded:
    /// it does not change any response.
    #[serde(skip, default = "unspecified_listen")]
    pub listen: SocketAddr,
    /// Where session recordings go (never the golden `recordings/`). Not recorded.
    #[serde(skip)]
    pub sessions_dir: PathBuf,
    /// The id the next CreateSession gets instead of a random one: a replay re-creates the
    /// recorded session under its recorded id. Never set by flags; not recorded.
    #[serde(skip)]
    pub forced_session_id: Option<String>,
    /// Whether sessions are recorded.
    pub record_sessions: bool,
    /// Where recordings' log times come from.
    pub record_clock: crate::recording::RecordClock,
    /// Threads for planning candidates in parallel (results never depend on it).
    pub planning_threads: usize,
    /// Fraction of the joint velocity and acceleration limits a solved trajectory may use when
    /// the request does not say, in (0, 1].
    pub speed_fraction: f64,
    /// The robot.
    pub robot: RobotSpec,
    /// Request limits.
    pub limits: Limits,
    /// The operator token robot-moving RPCs need, if any. Never recorded.
    #[serde(skip)]
    pub operator_token: Option<String>,
    /// A session unused for this long is closed (its recording finished).
    #[serde(with = "duration_s")]
    pub session_idle_timeout: Duration,
    /// How often idle sessions are looked for.
    #[serde(with = "duration_s")]
    pub idle_sweep_period: Duration,
    /// How long an Execute may keep the arm moving after its client went away (stream dropped
    /// or no longer read) before the robot is stopped.
    #[serde(with = "duration_s")]
    pub execution_watchdog: Duration,
}

fn unspecified_listen() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

mod duration_s {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;

    pub(super) fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let seconds = f64::deserialize(d)?;
        Duration::try_from_secs_f64(seconds).map_err(serde::de::Error::custom)
    }
}

impl Config {
    /// A configuration with every default, listening on `listen`, recording into
    /// `sessions_dir`.
    pub fn new(listen: SocketAddr, sessions_dir: PathBuf) -> Self {
        Self {
            listen,
            sessions_dir,
            forced_session_id: None,
            record_sessions: true,
            record_clock: crate::recording::RecordClock::Wall,
            planning_threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
            speed_fraction: 0.8,
            robot: RobotSpec::Sim,
            limits: Limits::default(),
            operator_token: None,
            session_idle_timeout: Duration::from_secs(30 * 60),
            idle_sweep_period: Duration::from_secs(10),
            execution_watchdog: Duration::from_secs(1),
        }
    }

    /// Validates what the operator typed, reporting every problem at once.
    pub fn from_raw(raw: &RawConfig) -> Result<Self, ConfigErrors> {
        let mut errors = Vec::new();
        let listen = raw
            .listen
            .parse::<SocketAddr>()
            .map_err(|_| {
                errors.push(format!(
                    "listen {:?}: expected an address like 127.0.0.1:50051",
                    raw.listen
                ))
            })
            .ok();
        let sessions_dir = PathBuf::from(&raw.sessions_dir);
        if raw.sessions_dir.is_empty() {
            errors.push("sessions-dir: must not be empty".to_owned());
        } else if sessions_dir.file_name().is_some_and(|n| n == "recordings") {
            errors.push(format!(
                "sessions-dir {:?}: must not be the golden recordings/ folder",
                raw.sessions_dir
            ));
        }
        let robot = parse_robot(&raw.robot).map_err(|e| errors.push(e)).ok();
        let token = match (&raw.token, &raw.token_file) {
            (Some(_), Some(_)) => {
                errors.push("token: give HOLOPLAN_TOKEN or --token-file, not both".to_owned());
                None
            }
            (Some(t), None) => Some(t.trim().to_owned()),
            (None, Some(path)) => match std::fs::read_to_string(path) {
                Ok(text) => Some(text.lines().next().unwrap_or("").trim().to_owned()),
                Err(e) => {
                    errors.push(format!("token-file {path:?}: {e}"));
                    None
                }
            },
            (None, None) => None,
        };
        if token.as_deref() == Some("") {
            errors.push("token: must not be empty".to_owned());
        }
        if let Some(addr) = listen {
            // Anyone who can reach a non-loopback port could move the arm.
            if !addr.ip().is_loopback() && token.is_none() && !raw.insecure {
                errors.push(format!(
                    "listen {addr}: serving beyond this machine needs an operator token \
                     (HOLOPLAN_TOKEN or --token-file); pass --insecure to serve without one"
                ));
            }
        }
        match (listen, robot) {
            (Some(listen), Some(robot)) if errors.is_empty() => {
                let mut config = Self::new(listen, sessions_dir);
                config.robot = robot;
                config.operator_token = token;
                Ok(config)
            }
            _ => Err(ConfigErrors(errors)),
        }
    }
}

/// Every problem found in a configuration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid configuration:\n  {}", .0.join("\n  "))]
pub struct ConfigErrors(pub Vec<String>);

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(listen: &str, dir: &str, robot: &str) -> RawConfig {
        RawConfig {
            listen: listen.into(),
            sessions_dir: dir.into(),
            robot: robot.into(),
            ..RawConfig::default()
        }
    }

    #[test]
    fn non_loopback_needs_a_token_or_insecure() {
        let e = Config::from_raw(&raw("0.0.0.0:50051", "s", "sim")).unwrap_err();
        assert!(e.to_string().contains("--insecure"), "{e}");
        let insecure = RawConfig {
            insecure: true,
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        assert!(Config::from_raw(&insecure).is_ok());
        let token = RawConfig {
            token: Some("t0k".into()),
            ..raw("0.0.0.0:50051", "s", "sim")
        };
        assert_eq!(
            Config::from_raw(&token).unwrap().operator_token.as_deref(),
            Some("t0k")
        );
        let both = RawConfig {
            token: Some("a".into()),
            token_file: Some("/nonexistent".into()),
            ..raw("127.0.0.1:1", "s", "sim")
        };
        assert!(Config::from_raw(&both).is_err());
    }

    #[test]
    fn defaults_parse() {
        let c = Config::from_raw(&raw("127.0.0.1:50051", "./sessions", "sim")).unwrap();
        assert_eq!(c.robot, RobotSpec::Sim);
        assert_eq!(c.limits, Limits::default());
    }

    #[test]
    fn robot_uris() {
        assert_eq!(
            parse_robot("kortex://192.168.1.10").unwrap(),
            RobotSpec::Kortex {
                host: "192.168.1.10".into(),
                port: 10000
            }
        );
        assert_eq!(
            parse_robot("kortex://arm.local:10005").unwrap(),
            RobotSpec::Kortex {
                host: "arm.local".into(),
                port: 10005
            }
        );
        assert!(parse_robot("kortex://").is_err());
        assert!(parse_robot("kortex://h:0").is_err());
        assert!(parse_robot("kortex://h:99999").is_err());
        assert!(parse_robot("ros://x").is_err());
    }

    #[test]
    fn the_recorded_config_reads_back() {
        let mut c = Config::from_raw(&raw("127.0.0.1:50051", "./s", "kortex://arm:10001")).unwrap();
        c.limits.max_candidates = 7;
        c.session_idle_timeout = Duration::from_millis(1500);
        let json = serde_json::to_string(&c).unwrap();
        let back: Config = serde_json::from_str(&json).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), json);
        assert_eq!(back.limits.max_candidates, 7);
        assert_eq!(back.session_idle_timeout, Duration::from_millis(1500));
        assert_eq!(back.forced_session_id, None);
    }

    #[test]
    fn every_error_is_reported_at_once() {
        let e = Config::from_raw(&raw("nonsense", "recordings", "robot")).unwrap_err();
        assert_eq!(e.0.len(), 3, "{e}");
        assert!(e.to_string().contains("listen"));
        assert!(e.to_string().contains("sessions-dir"));
        assert!(e.to_string().contains("robot"));
    }
}
