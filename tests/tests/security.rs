//! The secure site (`fleet_configs/zenoh/secure-*.json5`), in process on loopback: TLS with
//! mutual authentication, user/password, and the router's access-control list.
//!
//! Every test builds a site the way docs/DEPLOY.md tells a user to: a CA, a router
//! certificate, one certificate per robot with its id as common name, a users file, and the
//! shipped configs copied beside them with only the addresses and passwords filled in. The
//! certificates are made at test time (rcgen); the router is a Zenoh session in router mode
//! listening on `tls/127.0.0.1:0`.

#![allow(clippy::unwrap_used)] // test code

use cape_agent::net::{check_access, Link, NetError};
use cape_agent::zenoh_config::{self, ZenohConfigError};
use cape_agent::Method;
use cape_planner::fleet::Fleet;
use cape_protocol::{encode, keys, AgentId, FleetId, Pose};
use cape_tests::{fleet_configs, within, InProcessFleet, Network};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    SanType,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Duration;

const FLEET: &str = "lot";
const ROBOTS: [&str; 3] = ["car_1", "car_2", "car_3"];

/// A certificate authority: its certificate (PEM) and what signs with it.
struct Ca {
    pem: String,
    issuer: Issuer<'static, KeyPair>,
}

impl Ca {
    fn new(name: &str) -> Ca {
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, name);
        let key = KeyPair::generate().unwrap();
        let cert = params.self_signed(&key).unwrap();
        Ca {
            pem: cert.pem(),
            issuer: Issuer::new(params, key),
        }
    }

    /// A leaf certificate and its private key (PEM), common name `cn`.
    fn leaf(&self, cn: &str, server: bool) -> (String, String) {
        let names: Vec<String> = if server {
            vec!["localhost".to_string()]
        } else {
            vec![]
        };
        let mut params = CertificateParams::new(names).unwrap();
        if server {
            params
                .subject_alt_names
                .push(SanType::IpAddress(std::net::Ipv4Addr::LOCALHOST.into()));
        }
        params.distinguished_name.push(DnType::CommonName, cn);
        params.extended_key_usages = vec![if server {
            ExtendedKeyUsagePurpose::ServerAuth
        } else {
            ExtendedKeyUsagePurpose::ClientAuth
        }];
        let key = KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &self.issuer).unwrap();
        (cert.pem(), key.serialize_pem())
    }
}

/// One site on disk: the router's folder and one folder per robot, as deployed.
struct Site {
    root: PathBuf,
    ca: Ca,
    router: zenoh::Session,
    /// `tls/localhost:<port>`: the router's address as the robots write it.
    endpoint: String,
}

static SITES: AtomicU32 = AtomicU32::new(0);

fn shipped(name: &str) -> String {
    std::fs::read_to_string(fleet_configs().join("zenoh").join(name)).unwrap()
}

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

/// The password of a robot (or the operator) in this test's users file.
fn password(user: &str) -> String {
    format!("pw-{user}-7f3a")
}

impl Site {
    /// Makes the CA and certificates, writes the router's folder from the shipped
    /// `secure-router.json5` (`edit` may change its text, e.g. the ACL) and starts it.
    async fn start(edit: impl FnOnce(String) -> String) -> Site {
        cape_tests::init_logging();
        let n = SITES.fetch_add(1, Ordering::Relaxed);
        let root = std::env::temp_dir().join(format!("cape-site-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let ca = Ca::new("CaPE test site CA");
        let dir = root.join("router");
        let (cert, key) = ca.leaf("router", true);
        write(&dir.join("certs/ca.pem"), &ca.pem);
        write(&dir.join("certs/router.pem"), &cert);
        write(&dir.join("certs/router-key.pem"), &key);
        let users: String = ROBOTS
            .iter()
            .chain(&["operator"])
            .map(|u| format!("{u}:{}\n", password(u)))
            .collect();
        write(&dir.join("users.txt"), &users);
        let text = shipped("secure-router.json5").replace("tls/0.0.0.0:7447", "tls/127.0.0.1:0");
        let path = dir.join("router.json5");
        write(&path, &edit(text));
        let config = zenoh_config::load(Some(&path)).unwrap();
        let router = within("open the router", zenoh::open(config))
            .await
            .unwrap();
        let port = router
            .info()
            .locators()
            .await
            .into_iter()
            .map(|l| l.to_string())
            .find_map(|l| l.strip_prefix("tls/127.0.0.1:").map(str::to_string))
            .expect("the router listens on TLS");
        Site {
            root,
            ca,
            router,
            endpoint: format!("tls/localhost:{port}"),
        }
    }

    /// Deploys `user` (a robot or the operator) with a certificate from `ca` (the site's
    /// unless given) and `password`, from the shipped `secure-robot.json5`; returns the path
    /// of its config.
    fn deploy(&self, user: &str, password: &str, ca: Option<&Ca>) -> PathBuf {
        let dir = self
            .root
            .join(format!("{user}-{}", SITES.fetch_add(1, Ordering::Relaxed)));
        let (cert, key) = ca.unwrap_or(&self.ca).leaf(user, false);
        write(&dir.join("certs/ca.pem"), &self.ca.pem);
        write(&dir.join("certs/robot.pem"), &cert);
        write(&dir.join("certs/robot-key.pem"), &key);
        let text = shipped("secure-robot.json5")
            .replace("tls/router.site.example:7447", &self.endpoint)
            .replace("user: \"car_1\"", &format!("user: \"{user}\""))
            .replace(
                "password: \"change-me\"",
                &format!("password: \"{password}\""),
            )
            // A test need not wait 10 s for a refusal.
            .replace("timeout_ms: 10000", "timeout_ms: 3000");
        let path = dir.join("robot.json5");
        write(&path, &text);
        path
    }

    /// The config of a correctly deployed `user`.
    fn config(&self, user: &str) -> zenoh::Config {
        zenoh_config::load(Some(&self.deploy(user, &password(user), None))).unwrap()
    }

    async fn open(&self, user: &str) -> zenoh::Session {
        within("open a robot session", zenoh::open(self.config(user)))
            .await
            .unwrap()
    }

    async fn close(self) {
        let _ = within("router close", self.router.close()).await;
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn fleet_id() -> FleetId {
    FleetId::new(FLEET).unwrap()
}

fn id(s: &str) -> AgentId {
    AgentId::new(s).unwrap()
}

/// Robots with valid certificates and passwords join the site, negotiate the head-on
/// aisle and park; the operator, a client too, sees all of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn robots_with_valid_credentials_join_and_negotiate() {
    let site = Arc::new(Site::start(|t| t).await);
    let operator = site.open("operator").await;
    let robots = site.clone();
    let network = Network {
        hub: operator,
        endpoints: vec![site.endpoint.clone()],
        session_for: Arc::new(move |id| robots.config(id)),
    };
    let path = fleet_configs().join("parking_lot_2car.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("step_hz = 5 ", "step_hz = 20 ");
    let fleet = Fleet::from_toml_str(&text, "parking_lot_2car.toml", &fleet_configs()).unwrap();
    assert_eq!(
        fleet.name, FLEET,
        "the secure configs are written for fleet {FLEET}"
    );
    let run = InProcessFleet::start_on(network, fleet, &[], Method::Cape).await;
    // Each robot's own access check passes under the ACL.
    for robot in ["car_1", "car_2"] {
        let s = site.open(robot).await;
        let checked = check_access(
            &s,
            site.config(robot),
            &fleet_id(),
            &id(robot),
            Duration::from_secs(10),
        )
        .await;
        assert!(checked.is_ok(), "{robot}: {checked:?}");
        let _ = within("close", s.close()).await;
    }
    run.wait_for_goals(&["car_1", "car_2"], Duration::from_secs(300))
        .await;
    let (opened, seen_gap) = run.observer.with(|s| {
        // Any message of a round: the router can drop the operator's link for a moment (it
        // reconnects), and the open may be what it missed.
        let opened = !s.sessions.is_empty();
        (opened, s.min_gap.clone())
    });
    // Measured where the bodies truly were: the router can drop poses on their way to the
    // observer as it can to the vehicles.
    let gap = run.closest_approach();
    let reports = run.stop().await;
    eprintln!("closest approach: {gap:?}; from the poses the operator saw: {seen_gap:?}");
    assert!(opened, "the operator saw no negotiation");
    for robot in ["car_1", "car_2"] {
        assert!(
            reports[robot].negotiations >= 1,
            "{robot} did not negotiate: {:?}",
            reports[robot]
        );
    }
    assert!(
        gap.as_ref().is_some_and(|a| a.gap > 0.0),
        "vehicles touched: {gap:?}"
    );
    Arc::try_unwrap(site).ok().unwrap().close().await;
}

/// A wrong password, a certificate from another CA, or a certificate for another robot's
/// name with this robot's password: the session does not open. (The right ones do.)
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_credentials_cannot_join() {
    let site = Site::start(|t| t).await;
    let good = zenoh_config::load(Some(&site.deploy("car_1", &password("car_1"), None))).unwrap();
    let s = within("open with good credentials", zenoh::open(good))
        .await
        .expect("good credentials open");
    let _ = within("close", s.close()).await;

    let wrong_password = zenoh_config::load(Some(&site.deploy("car_1", "guess", None))).unwrap();
    let rogue_ca = Ca::new("not the site CA");
    let untrusted = zenoh_config::load(Some(&site.deploy(
        "car_1",
        &password("car_1"),
        Some(&rogue_ca),
    )))
    .unwrap();
    let unknown_user =
        zenoh_config::load(Some(&site.deploy("intruder", "whatever", None))).unwrap();
    for (what, config) in [
        ("a wrong password", wrong_password),
        ("a certificate the site CA did not sign", untrusted),
        ("a user the router does not know", unknown_user),
    ] {
        let opened = within(what, zenoh::open(config)).await;
        assert!(opened.is_err(), "a robot with {what} joined the site");
    }
    site.close().await;
}

/// Under the ACL a joined robot cannot put a pose under another robot's key; what it may
/// put under its own key but in another's name is then dropped by the receiver's id check.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_cannot_speak_for_another() {
    let site = Site::start(|t| t).await;
    let fleet = fleet_id();
    let operator = site.open("operator").await;
    let seen = operator
        .declare_subscriber(keys::fleet_subscription(&fleet))
        .await
        .unwrap();
    // car_2's agent-side wiring, with its drop counters.
    let (tx, mut rx) = tokio::sync::mpsc::channel(64);
    let car_2 = site.open("car_2").await;
    let link = Link::with_session(car_2, fleet.clone(), id("car_2"), tx)
        .await
        .unwrap();
    let car_1 = site.open("car_1").await;
    let marker = |x: f64, claims: &str| encode(&Pose::new(id(claims), 1, x, 500.0, 0.0));
    // Until the routes are up, and a while after: car_1 puts a pose in car_2's name on
    // car_2's key (the ACL must stop it), then on its own key (the ACL lets it through; the
    // receiver must drop it), then a pose of its own (delivered, proving the path works).
    let mut own_seen = false;
    let mut spoofed_dropped = false;
    let mut foreign_key_seen = false;
    for _ in 0..100 {
        car_1
            .put(keys::pose(&fleet, &id("car_2")), marker(111.0, "car_2"))
            .await
            .unwrap();
        car_1
            .put(keys::pose(&fleet, &id("car_1")), marker(222.0, "car_2"))
            .await
            .unwrap();
        car_1
            .put(keys::pose(&fleet, &id("car_1")), marker(333.0, "car_1"))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        while let Ok(Some(sample)) = seen.try_recv() {
            let key = sample.key_expr().as_str().to_string();
            let body = String::from_utf8_lossy(&sample.payload().to_bytes()).to_string();
            if key.ends_with("car_2/pose") && body.contains("111") {
                foreign_key_seen = true;
            }
            if key.ends_with("car_1/pose") && body.contains("333") {
                own_seen = true;
            }
        }
        while let Ok(ev) = rx.try_recv() {
            if let cape_agent::net::Inbound::Pose(p) = ev {
                assert_ne!(p.id.as_str(), "car_2", "a pose in car_2's name got through");
            }
        }
        spoofed_dropped = link.drops().snapshot().spoofed > 0;
        if own_seen && spoofed_dropped {
            break;
        }
    }
    assert!(own_seen, "car_1's own pose never reached the operator");
    assert!(!foreign_key_seen, "the ACL let car_1 put under car_2's key");
    assert!(
        spoofed_dropped,
        "car_2 did not drop a pose claiming its name on car_1's key: {:?}",
        link.drops().snapshot()
    );
    link.close().await;
    let _ = within("close", car_1.close()).await;
    let _ = within("close", operator.close()).await;
    site.close().await;
}

/// An ACL that does not give a robot its own keys: that robot's start-up access check fails
/// and names the keys it needs; a robot the ACL does cover passes.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_acl_that_denies_a_robot_its_own_keys_fails_its_start() {
    let site = Site::start(|t| {
        t.replace(
            "\"cape/lot/agent/car_1/**\"",
            "\"cape/lot/agent/nobody/**\"",
        )
    })
    .await;
    let fleet = fleet_id();
    let car_2 = site.open("car_2").await;
    check_access(
        &car_2,
        site.config("car_2"),
        &fleet,
        &id("car_2"),
        Duration::from_secs(10),
    )
    .await
    .expect("car_2 keeps its keys");
    let car_1 = site.open("car_1").await;
    let err = check_access(
        &car_1,
        site.config("car_1"),
        &fleet,
        &id("car_1"),
        Duration::from_secs(2),
    )
    .await
    .expect_err("car_1 has lost its keys");
    assert!(matches!(err, NetError::AccessDenied { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("cape/lot/agent/car_1/probe") && text.contains("cape/lot/agent/car_1/**"),
        "{text}"
    );
    let _ = within("close", car_1.close()).await;
    let _ = within("close", car_2.close()).await;
    site.close().await;
}

/// A robot config naming a certificate that is not there fails to load, naming the key and
/// the file, before any connection is tried.
#[test]
fn a_missing_certificate_is_named() {
    let dir = std::env::temp_dir().join(format!("cape-nocert-{}", std::process::id()));
    let path = dir.join("robot.json5");
    write(&path, &shipped("secure-robot.json5"));
    write(&dir.join("certs/ca.pem"), "not checked here");
    let err = zenoh_config::load(Some(&path)).expect_err("certificates are missing");
    let text = err.to_string();
    assert!(
        matches!(
            err,
            ZenohConfigError::MissingFile {
                key: "transport/link/tls/connect_private_key",
                ..
            } | ZenohConfigError::MissingFile {
                key: "transport/link/tls/connect_certificate",
                ..
            }
        ),
        "{text}"
    );
    assert!(
        text.contains("robot.json5") && text.contains("certs/robot"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
