//! Zenoh configuration for an agent: a JSON5 file given with `--zenoh`, or the laptop
//! default shipped as `fleet_configs/zenoh/laptop.json5`.
//!
//! The files a config names (TLS certificates and keys, the user/password dictionary) are
//! taken relative to the config file, as every path in our own files is, and must exist when
//! the config is loaded: a missing certificate is reported with the key that names it before
//! any session opens, not as a failed handshake later.

use std::path::{Path, PathBuf};

/// The threads of Zenoh's own runtimes in the simulator's process, unless the user sets
/// `ZENOH_RUNTIME`: every one of them (transmit, application, acceptor, network) handed over
/// to the receive runtime and its two threads. Zenoh's default is six threads in five
/// runtimes; with every agent's session in the simulator's process (`--in-process`) on a
/// laptop of two cores, every message then crossed threads that waited for a core (the
/// figures: docs/BENCHMARKS.md, "seventh session"). The agent binary keeps Zenoh's default:
/// one session per process gains little, and a live fleet's timing is not to be moved for it.
pub const ZENOH_RUNTIME_DEFAULT: &str =
    "(tx: (handover: rx), app: (handover: rx), acc: (handover: rx), net: (handover: rx))";

/// Sets [`ZENOH_RUNTIME_DEFAULT`] as `ZENOH_RUNTIME` when the user has not set it. Zenoh
/// reads the variable once, when it first starts a runtime, so call this first thing in
/// `main`, before any thread is started (setting the environment is not safe once threads
/// may read it).
pub fn use_default_zenoh_runtime() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", ZENOH_RUNTIME_DEFAULT);
    }
}

/// The laptop default: peers on loopback meeting at a rendezvous port, no multicast. The
/// same text as `fleet_configs/zenoh/laptop.json5`, built in so the binary needs no file.
pub const LAPTOP_CONFIG: &str = include_str!("../../fleet_configs/zenoh/laptop.json5");

/// Why a Zenoh configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read Zenoh config: {source}")]
    Read {
        /// The file named with `--zenoh`.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid Zenoh JSON5 config (Zenoh's message names the key or line).
    #[error("{origin}: invalid Zenoh config: {message}")]
    Invalid {
        /// The file, or `built-in laptop config`.
        origin: String,
        /// What Zenoh said.
        message: String,
    },
    /// A file the config names (a certificate, a key, the password dictionary) is missing.
    #[error("{origin}: {key} names {path}, which cannot be read: {source}")]
    MissingFile {
        /// The config file.
        origin: String,
        /// The config key, e.g. `transport/link/tls/root_ca_certificate`.
        key: &'static str,
        /// The path, resolved against the config file's folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// The config keys whose values are paths of files the session reads at start.
pub const FILE_KEYS: [&str; 6] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
];

/// Loads the config at `path`, or the laptop default when `path` is `None`.
pub fn load(path: Option<&Path>) -> Result<zenoh::Config, ZenohConfigError> {
    match path {
        None => parse(LAPTOP_CONFIG, "built-in laptop config"),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| ZenohConfigError::Read {
                path: p.to_path_buf(),
                source,
            })?;
            let origin = p.display().to_string();
            let mut config = parse(&text, &origin)?;
            let base = p.parent().unwrap_or_else(|| Path::new("."));
            resolve_files(&mut config, base, &origin)?;
            Ok(config)
        }
    }
}

/// Resolves every file the config names ([`FILE_KEYS`]) against `base` and checks that it
/// can be read.
pub fn resolve_files(
    config: &mut zenoh::Config,
    base: &Path,
    origin: &str,
) -> Result<(), ZenohConfigError> {
    for key in FILE_KEYS {
        let Some(named) = file_at(config, key) else {
            continue;
        };
        let path = base.join(&named);
        if let Err(source) = std::fs::File::open(&path) {
            return Err(ZenohConfigError::MissingFile {
                origin: origin.to_string(),
                key,
                path,
                source,
            });
        }
        if path != Path::new(&named) {
            let value = serde_json::to_string(&path.display().to_string())
                .unwrap_or_else(|_| "null".to_string());
            config
                .insert_json5(key, &value)
                .map_err(|e| ZenohConfigError::Invalid {
                    origin: origin.to_string(),
                    message: format!("{key}: {e}"),
                })?;
        }
    }
    Ok(())
}

/// The path at `key`, if the config sets one.
fn file_at(config: &zenoh::Config, key: &str) -> Option<String> {
    let json = config.get_json(key).ok()?;
    serde_json::from_str::<Option<String>>(&json).ok().flatten()
}

/// The session's mode as the config sets it (`peer` when unset, as Zenoh's default).
pub fn mode(config: &zenoh::Config) -> String {
    mode_of(config.get_json("mode").ok())
}

/// The mode an open session runs in (as [`mode`]).
pub fn session_mode(session: &zenoh::Session) -> String {
    mode_of(session.config().get("mode").ok())
}

/// The mode a config's `mode` entry (JSON) names, `peer` when unset.
fn mode_of(json: Option<String>) -> String {
    json.and_then(|j| serde_json::from_str::<Option<String>>(&j).ok().flatten())
        .unwrap_or_else(|| "peer".to_string())
}

/// Parses JSON5 config text; `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> Result<zenoh::Config, ZenohConfigError> {
    zenoh::Config::from_json5(text).map_err(|e| ZenohConfigError::Invalid {
        origin: origin.to_string(),
        message: e.to_string(),
    })
}

/// A config for in-process tests and child processes on one machine: a peer listening on
/// `tcp/127.0.0.1:0` (the OS picks the port), connecting to `connect`, with multicast
/// scouting off so nothing leaves loopback.
pub fn loopback_peer(connect: &[String]) -> Result<zenoh::Config, ZenohConfigError> {
    let endpoints = serde_json::to_string(connect).unwrap_or_else(|_| "[]".to_string());
    let text = format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: ["tcp/127.0.0.1:0"] }},
  connect: {{ endpoints: {endpoints}, timeout_ms: 0, exit_on_failure: false,
             retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: true }} }},
}}"#
    );
    parse(&text, "loopback peer config")
}

/// A config for an agent that reaches everyone through one router on this machine (the
/// simulator's): a client connecting to `connect`, multicast scouting off. One TCP link per
/// agent, and the router batches what it forwards, where peers would mesh into N² links
/// each carrying a message at a time.
pub fn loopback_client(connect: &[String]) -> Result<zenoh::Config, ZenohConfigError> {
    parse(&client_json5(connect), "loopback client config")
}

/// The JSON5 text of [`loopback_client`] (the launcher writes it to the run folder for
/// agent processes).
pub fn client_json5(connect: &[String]) -> String {
    let endpoints = serde_json::to_string(connect).unwrap_or_else(|_| "[]".to_string());
    format!(
        r#"{{
  mode: "client",
  connect: {{ endpoints: {endpoints}, timeout_ms: 0, exit_on_failure: false,
             retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
  scouting: {{ multicast: {{ enabled: false }} }},
}}"#
    )
}

/// The TCP endpoints a session listens on, e.g. `tcp/127.0.0.1:41234`, for others to
/// connect to.
pub async fn listen_endpoints(session: &zenoh::Session) -> Vec<String> {
    session
        .info()
        .locators()
        .await
        .into_iter()
        .map(|l| l.to_string())
        .filter(|l| l.starts_with("tcp/"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laptop_default_parses() {
        assert!(load(None).is_ok());
    }

    #[test]
    fn every_shipped_zenoh_config_parses() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs/zenoh");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).expect("fleet_configs/zenoh") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "json5") {
                match load(Some(&path)) {
                    Ok(_) => {}
                    // The secure configs name certificates each site makes for itself.
                    Err(ZenohConfigError::MissingFile { key, .. })
                        if path.to_string_lossy().contains("secure-") =>
                    {
                        assert!(FILE_KEYS.contains(&key));
                    }
                    Err(e) => panic!("{e}"),
                }
                n += 1;
            }
        }
        assert!(n >= 7, "expected the shipped configs, found {n}");
    }

    #[test]
    fn bad_config_names_the_file() {
        let dir = std::env::temp_dir().join(format!("cape-zcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let path = dir.join("bad.json5");
        std::fs::write(&path, "{ mode: \"peer\", listen: { endpoints: 7 } }").expect("write");
        let err = load(Some(&path)).expect_err("must fail").to_string();
        assert!(err.contains("bad.json5"), "{err}");
        let missing = load(Some(&dir.join("missing.json5"))).expect_err("must fail");
        assert!(matches!(missing, ZenohConfigError::Read { .. }));
        // A certificate that is not there is named with its key, relative to the file.
        let tls = dir.join("tls.json5");
        std::fs::write(
            &tls,
            "{ mode: \"client\", transport: { link: { tls: { root_ca_certificate: \"certs/ca.pem\" } } } }",
        )
        .expect("write");
        let err = load(Some(&tls)).expect_err("must fail");
        let text = err.to_string();
        assert!(
            matches!(
                err,
                ZenohConfigError::MissingFile {
                    key: "transport/link/tls/root_ca_certificate",
                    ..
                }
            ),
            "{text}"
        );
        assert!(
            text.contains("tls.json5") && text.contains("certs/ca.pem"),
            "{text}"
        );
        // Once it exists, the config takes the path resolved against the file's folder.
        std::fs::create_dir_all(dir.join("certs")).expect("certs");
        std::fs::write(dir.join("certs/ca.pem"), "x").expect("write");
        let config = load(Some(&tls)).expect("loads");
        let got = config
            .get_json("transport/link/tls/root_ca_certificate")
            .expect("key");
        assert!(
            got.contains(&dir.join("certs/ca.pem").display().to_string()),
            "{got}"
        );
        assert_eq!(mode(&config), "client");
    }
}
