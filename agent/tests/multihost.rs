//! A real fleet on a shared network: three `cape-agent` processes, each on a host of its own,
//! and a site router, on a network the test builds from Linux network namespaces. What is
//! tested is what the network can do to a fleet: a vehicle's link cut mid-run and brought
//! back, a vehicle whose traffic comes late and in bursts, and one whose clock is wrong.
//!
//! The network ([`Network`]; root only, so each test is skipped with a message where
//! namespaces cannot be made, and fails instead when `CAPE_REQUIRE_NETNS=1` is set, as CI
//! sets it):
//!
//! ```text
//!  cape<pid><t>r: the router host         cape<pid><t>h1 .. h3: the vehicles' hosts
//!  br0 10.231.0.1/24 ─┬─ vr1 ══ veth ══ vh1 10.231.0.11   zenoh router on 127.0.0.1:7447
//!  site zenoh router  ├─ vr2 ══ veth ══ vh2 10.231.0.12     └─ cape-agent, its client
//!  tcp/10.231.0.1:7447└─ vr3 ══ veth ══ vh3 10.231.0.13
//! ```
//!
//! Nothing is made in the machine's own namespace: the bridge, the veths and the addresses
//! live in namespaces the test created (named with its pid, so parallel and earlier runs never
//! meet), every Zenoh config lists its endpoints with multicast and gossip scouting off, and
//! the hosts have no route beyond the bridge. A `Drop` guard kills whatever still runs in the
//! namespaces and deletes them, on success, failure and panic.
//!
//! Each vehicle's host runs its own Zenoh router (as a robot runs its onboard `zenohd`),
//! connected to the site router, and the agent is a client of it. That router also records
//! the vehicle's own poses as it publishes them, so the whole trajectory of every vehicle is
//! known, on one clock, even while its link is down or late: the "nothing collides" checks run
//! on those recordings, not on what the site router happened to receive.
//!
//! Processes: a process opens sockets only in its own network namespace, so the test (in the
//! machine's namespace) makes the network and runs the scenario as a second copy of this test
//! binary in the router host's namespace (`ip netns exec`, role `scenario`): the site router,
//! an observer of the fleet's traffic on it, and any link impairment. The scenario starts one
//! copy per vehicle host (role `host`: the onboard router and its recorder) and the agents
//! (`cape-agent run --body kinematic`, the real binary). Every child holds its parent's pipe
//! as standard input (the agents with `--stop-on-stdin-close`) and stops when it closes, so no
//! process outlives the test, even one killed by SIGKILL; `Drop` guards also kill and reap.
//!
//! Impairments: the kernels we run on may lack `sch_netem`, so the late and bursty link is a
//! proxy on the router host between that vehicle's host router and the site router, which
//! holds every byte for a delay with jitter and releases them in slots (both directions);
//! the skewed clock is `faketime` on the agent (wall clock only; monotonic time is real).
//!
//! Timing: the vehicles run live (their own 5 Hz step timers), every wait has a generous limit,
//! and what is asserted is outcomes (who saw whom go, who held for whom, who reached its goal,
//! how close any two vehicles came), never how long something took.

#![allow(clippy::unwrap_used)]

use cape_planner::collision::footprint_gap;
use cape_planner::fleet::Fleet;
use cape_planner::geom::{Footprint, Pose};
use cape_protocol::{decode, keys, parse_key, AgentId, FleetId, Key, KeyKind, SessionMsg};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{mpsc, Arc, Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::sample::SampleKind;
use zenoh::Wait;

// ------------------------------------------------------------------------------------------
// The tests

/// A vehicle stops in the north aisle; its link is cut; the two others, coming from the west
/// cross aisle, must get past it to their bays in row M1. Then its link comes back.
const CUT_FLEET: &str = r#"
# car_3 stops in the south half of the north aisle (a delivery stop) and is cut off there;
# car_1 and car_2 come up the west cross aisle and must pass north of it to bays 7 and 6.
# A wider trigger radius than the shipped fleets' keeps car_2, parked in bay 6, within
# range of car_3 (799 apart), so the two negotiate again once the link is back.
fleet = "multihost"
map = "{MAP}"

[world]
max_steps = 1000
trigger_radius = 900
cooldown_steps = 3
step_hz = 5
max_hold_steps = 10
seed = 0

[vehicle]
footprint = [450, 200]
max_step = 150
safety_margin = 30
separation = 60

[language]
backend = "offline"

[[agent]]
id = "car_1"
start = [355, 1800, -90]     # west cross aisle, facing north
goal = "7"                   # row M1, bay 8

[[agent]]
id = "car_2"
start = [1200, 2655, 180]    # south aisle, facing west
goal = "6"                   # row M1, bay 6

[[agent]]
id = "car_3"
start = [2100, 1080, 180]    # north aisle, south half, facing west
goal = [1800, 1080, 180]     # two steps on: the stop, in the others' way
"#;

#[test]
fn a_vehicle_cut_off_mid_run_is_kept_clear_of_and_rejoins() {
    multihost(&Spec {
        test: "a_vehicle_cut_off_mid_run_is_kept_clear_of_and_rejoins",
        tag: "c",
        fleet: CUT_FLEET,
        late: None,
        skewed: &[],
        body: cut_off,
    });
}

fn cut_off(run: &mut Run) {
    let cut = "car_3";
    let passing = ["car_1", "car_2"];
    // Parked, and its peers have heard it say so: a vehicle lost while it may still be
    // moving is kept clear of as far as it could have driven before it must hold, which
    // here would be most of the aisle.
    run.wait_until(
        &format!("{cut} parked at its stop in the aisle"),
        LIMIT,
        |s| s.parked_at_goal(&run.fleet, cut),
    );
    // Cut it off while the others are still on their way to it.
    let cut_at = now_us();
    run.set_link(cut, false);
    let went = run.wait_until(&format!("the site router sees {cut} go"), LIMIT, |s| {
        s.liveliness(cut, false, cut_at)
    });
    for id in passing {
        run.wait_until_log(id, &format!("{id} sees {cut} go"), LIMIT, |log| {
            peer_lost_line(log, cut).is_some()
        });
    }
    // Both get past it, to their goals, while it is gone: no one waits forever.
    run.wait_until(
        &format!("{passing:?} at their goals, past the lost {cut}"),
        PASS_LOST,
        |s| all_at_goal(s, &run.fleet, &passing),
    );
    let restored_at = now_us();
    run.set_link(cut, true);
    let back = run.wait_until(
        &format!("the site router sees {cut} alive again"),
        LIMIT,
        |s| s.liveliness(cut, true, restored_at),
    );
    run.wait_until(
        &format!("{cut} negotiating again after its link came back"),
        LIMIT,
        |s| s.spoke_after(cut, restored_at).map(|(t, _)| t),
    );
    let out = run.finish();

    let fp = out.fleet.vehicle.footprint;
    let (separation, max_step) = (out.fleet.vehicle.separation, out.fleet.vehicle.max_step);
    // The cut was a partition: the cut-off vehicle saw its peers go too.
    for id in passing {
        assert!(
            peer_lost_line(&out.logs[cut], id).is_some(),
            "{cut} never saw {id} go while its link was down:\n{}",
            out.logs[cut]
        );
    }
    // Each passing vehicle was held by the runtime guard for the lost vehicle while its true
    // gap to it, less a whole step, was still wider than the separation: the lost vehicle's
    // last pose was grown by how far it could have moved.
    let stand = out.pose_at(cut, went).expect("the cut vehicle's pose");
    let moved = out.tracks[cut]
        .iter()
        .filter(|(t, _)| (cut_at..=back).contains(t))
        .map(|(_, p)| pose(p).distance(&stand))
        .fold(0.0, f64::max);
    assert!(
        moved < 1.0,
        "{cut} moved {moved:.0} from its stop while cut off (it was at its goal)"
    );
    for id in passing {
        let log = &out.logs[id];
        let lost_at = peer_lost_line(log, cut).unwrap();
        let holds: Vec<(u64, String)> = log
            .lines()
            .skip(lost_at)
            .filter(|l| l.contains("holding") && l.contains(&format!("to {cut}")))
            .filter_map(|l| Some((log_time_us(l)?, l.to_string())))
            .collect();
        assert!(
            !holds.is_empty(),
            "{id} was never held for the lost {cut}:\n{log}"
        );
        let inflated = holds.iter().any(|(t, _)| {
            out.pose_at(id, *t)
                .is_some_and(|p| footprint_gap(&fp, &p, &fp, &stand) > separation + max_step)
        });
        assert!(
            inflated,
            "{id}'s holds for {cut} all came within a step of it: {holds:#?}"
        );
        let replanned = log.contains("planning around a lost peer");
        eprintln!(
            "{id}: {} holds for the lost {cut}; planned around it: {replanned}",
            holds.len()
        );
    }
    // While it was gone, they kept the separation from where it stood.
    for id in passing {
        let gap = out.min_gap_between(id, cut, went, back);
        eprintln!("{id}: closest to the lost {cut}: {gap:.1}");
        assert!(
            gap >= separation - 1.0,
            "{id} came within {gap:.1} of the lost {cut} (separation {separation})"
        );
    }
    // And it negotiated again once back.
    let (t, msg) = out.seen.spoke_after(cut, restored_at).unwrap();
    eprintln!(
        "{cut} back at the site router {:.1} s after the restore; spoke {:.1} s after: {msg:?}",
        (back - restored_at) as f64 / 1e6,
        (t - restored_at) as f64 / 1e6
    );
}

/// Two cars head-on in the north aisle (as in `parking_lot_2car.toml`): they must meet,
/// negotiate and pass; a third crosses the lot on the south aisle, on a host of its own.
const MEET_FLEET: &str = r#"
# The trigger radius is wider than the shipped fleets' 700: on the late link each car sees
# the other's poses up to a second old, and its guard keeps a second of the other's motion
# (750) between them, so at 700 they would hold short of meeting and pass without a word.
fleet = "multihost"
map = "{MAP}"

[world]
max_steps = 1000
trigger_radius = 1200
cooldown_steps = 3
step_hz = 5
max_hold_steps = 10
seed = 0

[vehicle]
footprint = [450, 200]
max_step = 150
safety_margin = 30
separation = 60

[language]
backend = "offline"

[[agent]]
id = "car_1"
start = [1200, 905, 0]       # north aisle, facing east
goal = "4"

[[agent]]
id = "car_2"
start = [2800, 905, 180]     # north aisle, facing west: head-on with car_1
goal = "1"

[[agent]]
id = "car_3"
start = [1200, 2655, 0]      # south aisle, facing east
goal = "C"                   # row M2, charger
"#;

/// The head-on pair, with car_2's link late and bursty.
#[test]
fn a_peer_whose_poses_arrive_late_and_in_bursts() {
    multihost(&Spec {
        test: "a_peer_whose_poses_arrive_late_and_in_bursts",
        tag: "l",
        fleet: MEET_FLEET,
        late: Some("car_2"),
        skewed: &[],
        body: late_and_bursty,
    });
}

/// How car_2's link is impaired, both ways: every byte is held 300 ms plus up to 200 ms,
/// then released at the next 500 ms slot, so its poses (5 a second) come in twos and threes,
/// 0.3 to 1 s late.
const IMPAIRMENT: Impairment = Impairment {
    delay_ms: 300,
    jitter_ms: 200,
    slot_ms: 500,
};

fn late_and_bursty(run: &mut Run) {
    let late = "car_2";
    run.wait_until("every vehicle at its goal", EPISODE, |s| {
        all_at_goal(s, &run.fleet, &run.ids)
    });
    let out = run.finish();
    // The impairment was real: car_2's poses reached the site router late, and in bursts.
    let sent: BTreeMap<u64, u64> = out.tracks[late].iter().map(|(t, p)| (p.seq, *t)).collect();
    let arrived: Vec<(u64, u64)> = out
        .seen
        .poses
        .iter()
        .filter(|(_, p)| p.id.as_str() == late)
        .filter_map(|(t, p)| Some((*t, t.saturating_sub(*sent.get(&p.seq)?))))
        .collect();
    assert!(
        arrived.len() >= 10,
        "{} poses of {late} seen",
        arrived.len()
    );
    let mut lateness: Vec<u64> = arrived.iter().map(|(_, l)| *l).collect();
    lateness.sort_unstable();
    let median = lateness[lateness.len() / 2];
    let together = arrived
        .windows(2)
        .filter(|w| w[1].0.saturating_sub(w[0].0) < 30_000)
        .count();
    eprintln!(
        "{late}: {} poses, median {:.0} ms late, max {:.0} ms; {together} arrived within 30 ms \
         of the one before",
        arrived.len(),
        median as f64 / 1e3,
        lateness[lateness.len() - 1] as f64 / 1e3,
    );
    assert!(
        median >= IMPAIRMENT.delay_ms * 1000 / 2,
        "{late}'s poses were not late: median {median} µs"
    );
    assert!(
        together * 3 >= arrived.len(),
        "{late}'s poses did not come in bursts: {together} of {} together",
        arrived.len()
    );
    // And the others negotiated with it all the same.
    assert!(
        out.seen.spoke(late),
        "{late} never spoke in a session: {:#?}",
        out.seen.sessions
    );
}

/// The head-on pair, their wall clocks 135 s apart: car_1's 45 s slow, car_2's 90 s fast.
#[test]
fn peers_whose_clocks_are_skewed() {
    multihost(&Spec {
        test: "peers_whose_clocks_are_skewed",
        tag: "s",
        fleet: MEET_FLEET,
        late: None,
        skewed: SKEWS,
        body: skewed_clocks,
    });
}

/// Whose clock is off, and by how many seconds.
const SKEWS: &[(&str, i64)] = &[("car_1", -45), ("car_2", 90)];

fn skewed_clocks(run: &mut Run) {
    run.wait_until("every vehicle at its goal", EPISODE, |s| {
        all_at_goal(s, &run.fleet, &run.ids)
    });
    let out = run.finish();
    for (id, skew) in SKEWS {
        // The skew was real: the agent's own log is stamped by its clock.
        let first = out.logs[*id]
            .lines()
            .find_map(log_time_us)
            .expect("a stamped log line");
        let ahead_s = (first as i64 - out.started[*id] as i64) as f64 / 1e6;
        eprintln!("{id}'s clock: {ahead_s:+.1} s");
        assert!(
            (ahead_s - *skew as f64).abs() < 20.0,
            "{id}'s clock was {ahead_s:+.1} s off, not {skew:+} s"
        );
        // And it negotiated all the same.
        assert!(
            out.seen.spoke(id),
            "{id} never spoke in a session: {:#?}",
            out.seen.sessions
        );
    }
}

// ------------------------------------------------------------------------------------------
// What a test is

/// One multi-host test: its fleet, the impairments, and what it does once the fleet is up.
struct Spec {
    /// The test function's name (the scenario and the hosts are this test, re-run).
    test: &'static str,
    /// A letter that keeps the test's namespaces apart from its siblings'.
    tag: &'static str,
    /// The fleet file's text; `{MAP}` stands for the parking lot map's path.
    fleet: &'static str,
    /// The vehicle whose link is late and bursty ([`IMPAIRMENT`]).
    late: Option<&'static str>,
    /// The vehicles whose clocks are skewed, and by how many seconds.
    skewed: &'static [(&'static str, i64)],
    /// The scenario, run in the router host once every agent is alive at the site router.
    body: fn(&mut Run),
}

/// The bound on each wait of a scenario: a vehicle reaching a place, a router seeing a token.
const LIMIT: Duration = Duration::from_secs(60);

/// The bound on a whole episode (everyone at its goal). An episode takes well under a minute.
const EPISODE: Duration = Duration::from_secs(150);

/// The bound on getting past a lost vehicle: the lease, `max_hold_steps` held, a replan and
/// the drive take a quarter of this.
const PASS_LOST: Duration = Duration::from_secs(90);

/// The bound on the scenario process as a whole, past which the test kills it.
const SCENARIO_LIMIT: Duration = Duration::from_secs(420);

/// The Zenoh link lease, ms: a link silent this long is closed, its tokens undeclared.
const LEASE_MS: u64 = 3_000;

const ROLE: &str = "CAPE_MULTIHOST_ROLE";
/// How a child copy of this binary is asked to run the one test (after its name): ignored
/// or not, so that a test run with `--ignored` runs in its children too (without it they
/// would skip the test and report success).
const CHILD_TEST_ARGS: [&str; 4] = [
    "--exact",
    "--include-ignored",
    "--nocapture",
    "--test-threads=1",
];
const SUBNET: &str = "10.231.0";
const ROUTER_IP: &str = "10.231.0.1";
const ZENOH_PORT: u16 = 7447;
/// Where the late host's router connects: the impairing proxy in front of the site router.
const PROXY_PORT: u16 = 7448;

/// Multi-host tests run one at a time: each is three agents and four routers on a 2-core
/// machine.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn multihost(spec: &Spec) {
    match std::env::var(ROLE).as_deref() {
        Ok("host") => host_main(),
        Ok("scenario") => scenario_main(spec),
        _ => outer_main(spec),
    }
}

// ------------------------------------------------------------------------------------------
// The test process: the network, and the scenario inside it

fn outer_main(spec: &Spec) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(PoisonError::into_inner);
    if let Err(why) = namespaces_possible() {
        return skip(spec.test, &why);
    }
    if !spec.skewed.is_empty() {
        if let Err(why) = faketime_works() {
            return skip(spec.test, &why);
        }
    }
    sweep_stale_namespaces();
    let net = match Network::create(spec.tag, 3) {
        Ok(net) => net,
        Err(why) => return skip(spec.test, &format!("cannot build the test network: {why}")),
    };
    let dir = std::env::temp_dir().join(format!(
        "cape-multihost-{}-{}",
        std::process::id(),
        spec.tag
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the test's folder");
    let exe = std::env::current_exe().expect("the test binary");
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", &net.router()])
        .arg(&exe)
        .arg(spec.test)
        .args(CHILD_TEST_ARGS)
        .env(ROLE, "scenario")
        .env("CAPE_MH_DIR", &dir)
        .env("CAPE_MH_NS", &net.prefix);
    let mut procs = Procs::default();
    let started = Instant::now();
    procs.spawn("scenario", cmd, &dir.join("scenario.out"));
    let status = procs.wait("scenario", SCENARIO_LIMIT);
    let output = std::fs::read_to_string(dir.join("scenario.out")).unwrap_or_default();
    eprintln!("{output}");
    eprintln!(
        "{}: scenario {status:?} after {:.1} s",
        spec.test,
        started.elapsed().as_secs_f64()
    );
    drop(procs);
    drop(net);
    match status {
        Some(s) if s.success() => {
            assert!(
                output.contains("1 passed"),
                "the scenario did not run the test: {output}"
            );
            let _ = std::fs::remove_dir_all(&dir);
        }
        other => panic!(
            "the multi-host scenario failed ({other:?}; no status: killed after \
             {SCENARIO_LIMIT:?}); its output is above, its files in {}",
            dir.display()
        ),
    }
}

/// Is `CAPE_REQUIRE_NETNS` set (CI sets it where namespaces work)? Then a test that cannot
/// make its network fails rather than skips.
fn netns_required() -> bool {
    std::env::var("CAPE_REQUIRE_NETNS").is_ok_and(|v| !v.is_empty() && v != "0")
}

/// Skips the test with a message on the terminal (not the captured output), or fails it
/// under `CAPE_REQUIRE_NETNS`.
fn skip(test: &str, why: &str) {
    assert!(
        !netns_required(),
        "CAPE_REQUIRE_NETNS is set, but {test} cannot run: {why}"
    );
    let _ = writeln!(std::io::stderr(), "skipped {test}: {why}");
}

/// Root, and `ip netns add` works.
fn namespaces_possible() -> Result<(), String> {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let uid = status
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .unwrap_or("?");
    if uid != "0" {
        return Err(format!(
            "not root (effective uid {uid}): it builds its network from namespaces"
        ));
    }
    let probe = format!("cape{}probe", std::process::id());
    ip(&["netns", "add", &probe]).map_err(|e| format!("`ip netns add` fails: {e}"))?;
    ip(&["netns", "del", &probe])
}

/// Deletes the namespaces an earlier run of these tests left behind when it was killed
/// (a signal runs no `Drop`): ours by their names, `cape<pid><tag>r` and `cape<pid><tag>h<n>`,
/// whose test process (`<pid>`) is gone. (Their processes are gone too: each stopped when
/// its parent's pipe closed.)
fn sweep_stale_namespaces() {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some(name) = line.split_whitespace().next() else {
            continue;
        };
        let Some(rest) = name.strip_prefix("cape") else {
            continue;
        };
        let pid: String = rest.chars().take_while(char::is_ascii_digit).collect();
        let mut tail = rest[pid.len()..].chars();
        let ours = tail.next().is_some_and(|c| c.is_ascii_lowercase())
            && match tail.next() {
                Some('r') => tail.next().is_none(),
                Some('h') => {
                    let n: String = tail.collect();
                    !n.is_empty() && n.chars().all(|c| c.is_ascii_digit())
                }
                _ => false,
            };
        let gone = !pid.is_empty() && !Path::new(&format!("/proc/{pid}")).exists();
        if ours && gone {
            eprintln!("deleting {name}, left by an earlier run that was killed");
            let _ = ip(&["netns", "del", name]);
        }
    }
}

/// `faketime` is installed and skews the wall clock.
fn faketime_works() -> Result<(), String> {
    let out = Command::new("faketime")
        .args(["-f", "+3600s", "date", "+%s"])
        .env("FAKETIME_DONT_FAKE_MONOTONIC", "1")
        .output()
        .map_err(|e| format!("faketime is not installed (apt-get install faketime): {e}"))?;
    let faked: u64 = String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .map_err(|_| format!("faketime does not run: {out:?}"))?;
    if faked < now_us() / 1_000_000 + 3_000 {
        return Err(format!("faketime does not skew the clock: {out:?}"));
    }
    Ok(())
}

/// Runs `ip` with `args`; the error is its stderr.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn host_ip(host: usize) -> String {
    format!("{SUBNET}.{}", 10 + host)
}

/// The test's namespaces: a router host with a bridge, and vehicle hosts each linked to it
/// by a veth pair. Dropping it kills whatever still runs in them and deletes them (the links
/// go with them).
struct Network {
    prefix: String,
    made: Vec<String>,
}

impl Network {
    fn create(tag: &str, hosts: usize) -> Result<Network, String> {
        let mut net = Network {
            prefix: format!("cape{}{tag}", std::process::id()),
            made: vec![],
        };
        let r = net.router();
        net.add(&r)?;
        for i in 1..=hosts {
            let h = host_ns(&net.prefix, i);
            net.add(&h)?;
        }
        ip(&["-n", &r, "link", "set", "lo", "up"])?;
        ip(&["-n", &r, "link", "add", "br0", "type", "bridge"])?;
        ip(&[
            "-n",
            &r,
            "addr",
            "add",
            &format!("{ROUTER_IP}/24"),
            "dev",
            "br0",
        ])?;
        ip(&["-n", &r, "link", "set", "br0", "up"])?;
        for i in 1..=hosts {
            let h = host_ns(&net.prefix, i);
            let (vr, vh) = (format!("vr{i}"), format!("vh{i}"));
            ip(&[
                "-n", &r, "link", "add", &vr, "type", "veth", "peer", "name", &vh, "netns", &h,
            ])?;
            ip(&["-n", &r, "link", "set", &vr, "master", "br0"])?;
            ip(&["-n", &r, "link", "set", &vr, "up"])?;
            ip(&["-n", &h, "link", "set", "lo", "up"])?;
            ip(&[
                "-n",
                &h,
                "addr",
                "add",
                &format!("{}/24", host_ip(i)),
                "dev",
                &vh,
            ])?;
            ip(&["-n", &h, "link", "set", &vh, "up"])?;
        }
        Ok(net)
    }

    fn router(&self) -> String {
        format!("{}r", self.prefix)
    }

    fn add(&mut self, ns: &str) -> Result<(), String> {
        ip(&["netns", "add", ns])?;
        self.made.push(ns.to_string());
        Ok(())
    }
}

fn host_ns(prefix: &str, host: usize) -> String {
    format!("{prefix}h{host}")
}

impl Drop for Network {
    fn drop(&mut self) {
        for ns in self.made.iter().rev() {
            // Nothing should be left running; whatever is was started by this test.
            if let Ok(out) = Command::new("ip").args(["netns", "pids", ns]).output() {
                for pid in String::from_utf8_lossy(&out.stdout).split_whitespace() {
                    let _ = Command::new("kill")
                        .args(["-KILL", pid])
                        .stderr(Stdio::null())
                        .status();
                }
            }
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("cleaning up: {e}");
            }
        }
    }
}

/// Child processes, each holding a pipe from this one as its standard input. Dropping it
/// closes the pipes, gives the children a moment to stop on their own, then kills and reaps
/// them.
#[derive(Default)]
struct Procs {
    list: Vec<(String, Child)>,
}

impl Procs {
    /// Starts `cmd` as `name`, its stdout and stderr into `log`.
    fn spawn(&mut self, name: &str, mut cmd: Command, log: &Path) {
        let out = File::create(log).expect("a log file");
        let err = out.try_clone().expect("a log file");
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err));
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.list.push((name.to_string(), child));
    }

    fn child(&mut self, name: &str) -> &mut Child {
        let Some((_, c)) = self.list.iter_mut().find(|(n, _)| n == name) else {
            panic!("no process {name}")
        };
        c
    }

    /// Waits up to `limit` for `name` to end; kills it after that (`None`).
    fn wait(&mut self, name: &str, limit: Duration) -> Option<ExitStatus> {
        let child = self.child(name);
        let deadline = Instant::now() + limit;
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                return Some(status);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Closes `name`'s standard input (it stops) and waits up to `limit` for it to end.
    fn stop(&mut self, name: &str, limit: Duration) -> Option<ExitStatus> {
        drop(self.child(name).stdin.take());
        self.wait(name, limit)
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.list {
            drop(c.stdin.take());
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        for (_, c) in &mut self.list {
            while matches!(c.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

// ------------------------------------------------------------------------------------------
// The router host: site router, observer, impairment, the hosts and the agents

/// The site router: listens on the bridge only, no scouting, a short lease so that a cut
/// link is noticed (and its tokens undeclared) within seconds.
fn site_router_config() -> String {
    format!(
        r#"{{
  mode: "router",
  listen: {{ endpoints: ["tcp/{ROUTER_IP}:{ZENOH_PORT}"] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{ tx: {{ lease: {LEASE_MS}, keep_alive: 4 }} }} }},
}}"#
    )
}

/// A vehicle host's router: listens on the host's loopback for its agent, connects to
/// `upstream` and reconnects quickly when that link comes back.
fn host_router_config(upstream: &str) -> String {
    format!(
        r#"{{
  mode: "router",
  listen: {{ endpoints: ["tcp/127.0.0.1:{ZENOH_PORT}"] }},
  connect: {{ endpoints: ["{upstream}"], timeout_ms: 0, exit_on_failure: false,
             retry: {{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{ tx: {{ lease: {LEASE_MS}, keep_alive: 4 }} }} }},
}}"#
    )
}

/// The agents' config: a client of the router on its own host.
fn agent_client_config() -> String {
    format!(
        r#"{{
  mode: "client",
  connect: {{ endpoints: ["tcp/127.0.0.1:{ZENOH_PORT}"], timeout_ms: -1, exit_on_failure: false,
             retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
  scouting: {{ multicast: {{ enabled: false }} }},
}}"#
    )
}

fn env(key: &str) -> String {
    std::env::var(key).unwrap_or_else(|_| panic!("{key} is not set"))
}

/// The scenario: runs in the router host's namespace.
fn scenario_main(spec: &Spec) {
    // If the test that started this process goes, so does this process, and with it
    // (their standard input closes) every process it started.
    std::thread::spawn(|| {
        let _ = std::io::stdin().read_to_end(&mut Vec::new());
        std::process::exit(75);
    });
    let dir = PathBuf::from(env("CAPE_MH_DIR"));
    let prefix = env("CAPE_MH_NS");
    let fleet_configs = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fleet_configs")
        .canonicalize()
        .expect("fleet_configs/");
    let fleet_path = dir.join("fleet.toml");
    let map = fleet_configs.join("maps/parking_lot.toml");
    let mut text = spec.fleet.replace("{MAP}", &map.display().to_string());
    if spec.late.is_some() {
        // The late link holds every pose at least IMPAIRMENT.delay_ms: a delay all its poses
        // share, which no stamp can measure (the clocks may differ), so the fleet declares
        // its bound.
        text = text.replacen(
            "[world]\n",
            &format!("[world]\nmax_latency_ms = {}\n", IMPAIRMENT.delay_ms + 100),
            1,
        );
    }
    std::fs::write(&fleet_path, text).expect("write the fleet");
    let fleet = Fleet::load(&fleet_path).unwrap_or_else(|e| panic!("{e}"));
    let client_config = dir.join("agent-client.json5");
    std::fs::write(&client_config, agent_client_config()).expect("write the client config");

    let config = zenoh::Config::from_json5(&site_router_config()).expect("site router config");
    let router = zenoh::open(config).wait().expect("open the site router");
    let observer = Observer::new(&router, &fleet.name);
    let site = format!("tcp/{ROUTER_IP}:{ZENOH_PORT}");
    if spec.late.is_some() {
        start_proxy(
            &format!("{ROUTER_IP}:{PROXY_PORT}"),
            &format!("{ROUTER_IP}:{ZENOH_PORT}"),
            IMPAIRMENT,
        );
    }

    let exe = std::env::current_exe().expect("the test binary");
    let mut procs = Procs::default();
    let ids: Vec<String> = fleet.agents.iter().map(|a| a.id.clone()).collect();
    for (i, id) in ids.iter().enumerate() {
        let upstream = if spec.late == Some(id.as_str()) {
            format!("tcp/{ROUTER_IP}:{PROXY_PORT}")
        } else {
            site.clone()
        };
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &host_ns(&prefix, i + 1)])
            .arg(&exe)
            .arg(spec.test)
            .args(CHILD_TEST_ARGS)
            .env(ROLE, "host")
            .env("CAPE_MH_ID", id)
            .env("CAPE_MH_FLEET", &fleet.name)
            .env("CAPE_MH_UPSTREAM", upstream)
            .env("CAPE_MH_OUT", dir.join(format!("track-{id}.jsonl")));
        procs.spawn(&host_proc(id), cmd, &dir.join(format!("host-{id}.out")));
    }
    wait_until(
        "every host's router connected to the site router",
        LIMIT,
        || router.info().routers_zid().wait().count() >= ids.len(),
    );

    let mut started = BTreeMap::new();
    for (i, id) in ids.iter().enumerate() {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &host_ns(&prefix, i + 1)]);
        if let Some((_, skew)) = spec.skewed.iter().find(|(s, _)| *s == id.as_str()) {
            cmd.args(["faketime", "-f", &format!("{skew:+}s")])
                .env("FAKETIME_DONT_FAKE_MONOTONIC", "1");
        }
        cmd.arg(env!("CARGO_BIN_EXE_cape-agent"))
            .args(["run", "--fleet"])
            .arg(&fleet_path)
            .args(["--id", id, "--body", "kinematic", "--zenoh"])
            .arg(&client_config)
            .arg("--stop-on-stdin-close")
            .env(
                "RUST_LOG",
                "warn,cape_agent=info,zenoh_transport::unicast::establishment=off",
            )
            .env("NO_COLOR", "1");
        started.insert(id.clone(), now_us());
        procs.spawn(id, cmd, &dir.join(format!("agent-{id}.log")));
    }
    wait_until("every agent alive at the site router", LIMIT, || {
        observer.with(|s| ids.iter().all(|id| s.is_alive(id)))
    });

    let mut run = Run {
        dir,
        prefix,
        fleet,
        ids,
        observer,
        procs,
        started,
        router: Some(router),
    };
    (spec.body)(&mut run);
}

fn host_proc(id: &str) -> String {
    format!("host of {id}")
}

/// A running fleet, as the scenario sees it from the router host.
struct Run {
    dir: PathBuf,
    prefix: String,
    fleet: Fleet,
    ids: Vec<String>,
    observer: Observer,
    procs: Procs,
    /// When each agent was started, µs since the Unix epoch.
    started: BTreeMap<String, u64>,
    router: Option<zenoh::Session>,
}

impl Run {
    /// Takes `id`'s host off the network (`up = false`) or puts it back.
    fn set_link(&self, id: &str, up: bool) {
        let host = self.ids.iter().position(|i| i == id).expect("a vehicle") + 1;
        let ns = host_ns(&self.prefix, host);
        let dev = format!("vh{host}");
        ip(&[
            "-n",
            &ns,
            "link",
            "set",
            &dev,
            if up { "up" } else { "down" },
        ])
        .unwrap_or_else(|e| panic!("{e}"));
        eprintln!(
            "{}: {id}'s link {}",
            now_us(),
            if up { "restored" } else { "cut" }
        );
    }

    /// Waits until `cond` holds on what the site router saw; returns when (µs since the
    /// epoch).
    fn wait_until(
        &self,
        what: &str,
        limit: Duration,
        mut cond: impl FnMut(&Seen) -> Option<u64>,
    ) -> u64 {
        let deadline = Instant::now() + limit;
        let mut checked = Instant::now();
        loop {
            if let Some(at) = self.observer.with(&mut cond) {
                eprintln!("{}: {what}", now_us());
                return at;
            }
            if checked.elapsed() >= Duration::from_secs(1) {
                // A collision fails the test when it happens, not at a timeout after it.
                self.assert_no_collision();
                checked = Instant::now();
            }
            assert!(
                Instant::now() < deadline,
                "timed out after {limit:?} waiting for {what}; {}",
                self.context()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// What the fleet is doing: each vehicle's latest pose at the site router and the end of
    /// its log.
    fn context(&self) -> String {
        let mut out = String::new();
        for id in &self.ids {
            let latest = self.observer.with(|s| {
                s.poses
                    .iter()
                    .rev()
                    .find(|(_, p)| p.id.as_str() == id)
                    .map(|(_, p)| {
                        format!("step {:?} ({:.0}, {:.0}, {:.1})", p.step, p.x, p.y, p.theta)
                    })
            });
            let log = std::fs::read_to_string(self.dir.join(format!("agent-{id}.log")))
                .unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(6).collect();
            out.push_str(&format!(
                "\n{id}: last heard at {latest:?}; its log ends:\n"
            ));
            for l in tail.iter().rev() {
                out.push_str(&format!("    {l}\n"));
            }
        }
        out
    }

    /// The tracks recorded so far.
    fn tracks(&self) -> Tracks {
        self.ids
            .iter()
            .map(|id| {
                let text = std::fs::read_to_string(self.dir.join(format!("track-{id}.jsonl")))
                    .unwrap_or_default();
                (id.clone(), read_track(&text))
            })
            .collect()
    }

    fn logs(&self) -> BTreeMap<String, String> {
        self.ids
            .iter()
            .map(|id| {
                let log = std::fs::read_to_string(self.dir.join(format!("agent-{id}.log")))
                    .unwrap_or_default();
                (id.clone(), log)
            })
            .collect()
    }

    /// No two vehicles' footprints have overlapped so far.
    fn assert_no_collision(&self) {
        assert_apart(&self.fleet, &self.tracks(), &self.logs(), false);
    }

    /// Waits until `cond` holds on `id`'s log so far.
    fn wait_until_log(&self, id: &str, what: &str, limit: Duration, cond: impl Fn(&str) -> bool) {
        let path = self.dir.join(format!("agent-{id}.log"));
        wait_until(what, limit, || {
            cond(&std::fs::read_to_string(&path).unwrap_or_default())
        });
    }

    /// Stops the agents, then the hosts, and gathers what happened. Checks what every
    /// multi-host test asserts: every agent ended cleanly, every vehicle is at its goal, and
    /// no two vehicles' footprints ever overlapped.
    fn finish(&mut self) -> Finished {
        let mut status = BTreeMap::new();
        for id in &self.ids {
            status.insert(id.clone(), self.procs.stop(id, Duration::from_secs(20)));
        }
        for id in &self.ids {
            self.procs.stop(&host_proc(id), Duration::from_secs(10));
        }
        if let Some(router) = self.router.take() {
            let _ = router.close().wait();
        }
        let (logs, tracks) = (self.logs(), self.tracks());
        assert_apart(&self.fleet, &tracks, &logs, true);
        let seen = std::mem::take(
            &mut *self
                .observer
                .seen
                .lock()
                .unwrap_or_else(PoisonError::into_inner),
        );
        let out = Finished {
            fleet: self.fleet.clone(),
            logs,
            tracks,
            seen,
            started: self.started.clone(),
        };
        for id in &self.ids {
            let st = status[id];
            assert!(
                st.is_some_and(|s| s.success()),
                "agent {id} ended with {st:?}:\n{}",
                out.logs[id]
            );
            let goal = self.fleet.agent(id).expect("agent").goal_pose;
            let last = out.tracks[id].last().map(|(_, p)| pose(p));
            assert!(
                last.is_some_and(|p| p.distance(&goal) < 1.0),
                "{id} ended at {last:?}, not at its goal {goal:?}:\n{}",
                out.logs[id]
            );
        }
        out
    }
}

/// Every vehicle's poses as its own host's router received them, µs since the epoch.
type Tracks = BTreeMap<String, Vec<(u64, cape_protocol::Pose)>>;

/// Panics if two vehicles' footprints ever overlapped in `tracks`, with where they were
/// and what their logs said up to then; prints how close each pair came when `report`.
fn assert_apart(fleet: &Fleet, tracks: &Tracks, logs: &BTreeMap<String, String>, report: bool) {
    let gaps = pair_gaps(fleet, tracks, 0, u64::MAX);
    if report {
        for ((a, b), (gap, t)) in &gaps {
            eprintln!("closest {a} and {b} came: {gap:.1} (at {t})");
        }
    }
    for ((a, b), (gap, t)) in &gaps {
        assert!(
            *gap > 0.0,
            "{a} and {b} collided at {t}: {a} at {:?}, {b} at {:?} (as their own hosts \
             recorded them); their logs up to then:\n{}\n{}",
            pose_at(tracks, &exits(fleet), a, *t),
            pose_at(tracks, &exits(fleet), b, *t),
            log_until(&logs[a], *t, 15),
            log_until(&logs[b], *t, 15),
        );
    }
}

/// Polls `cond` every 50 ms until it holds, or panics with `what` after `limit`.
fn wait_until(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !cond() {
        assert!(
            Instant::now() < deadline,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!("{}: {what}", now_us());
}

/// Now, if every vehicle in `ids` was last heard at its goal.
fn all_at_goal(s: &Seen, fleet: &Fleet, ids: &[impl AsRef<str>]) -> Option<u64> {
    ids.iter()
        .all(|id| s.at_goal(fleet, id.as_ref()).is_some())
        .then(now_us)
}

fn pose(p: &cape_protocol::Pose) -> Pose {
    Pose::new(p.x, p.y, p.theta)
}

fn read_track(text: &str) -> Vec<(u64, cape_protocol::Pose)> {
    let mut track: Vec<(u64, cape_protocol::Pose)> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| {
            let t = v.get("t_us")?.as_u64()?;
            let p = serde_json::from_value(v.get("pose")?.clone()).ok()?;
            Some((t, p))
        })
        .collect();
    track.sort_by_key(|(t, _)| *t);
    track
}

/// Everything a finished run left: the site router's view, each vehicle's own track, the
/// agents' logs.
struct Finished {
    fleet: Fleet,
    logs: BTreeMap<String, String>,
    tracks: Tracks,
    seen: Seen,
    started: BTreeMap<String, u64>,
}

impl Finished {
    fn pose_at(&self, id: &str, t: u64) -> Option<Pose> {
        pose_at(&self.tracks, &exits(&self.fleet), id, t)
    }

    /// How close `a` and `b` came over the poses recorded in `[from, to]`.
    fn min_gap_between(&self, a: &str, b: &str, from: u64, to: u64) -> f64 {
        let key = if a < b {
            (a.to_string(), b.to_string())
        } else {
            (b.to_string(), a.to_string())
        };
        pair_gaps(&self.fleet, &self.tracks, from, to)
            .get(&key)
            .map_or(f64::INFINITY, |(g, _)| *g)
    }
}

/// Where `id` was at `t`: on its way from the pose it announced before `t` to the one it
/// announced next, as `Pose::lerp` moves a vehicle through a step (a kinematic body's move
/// takes the whole step); `None` before its first pose and after it left through an exit.
fn pose_at(tracks: &Tracks, exits: &[Pose], id: &str, t: u64) -> Option<Pose> {
    let track = tracks.get(id)?;
    let i = track.partition_point(|(at, _)| *at <= t);
    let (t0, p0) = track.get(i.checked_sub(1)?)?;
    match track.get(i) {
        Some((t1, p1)) if t1 > t0 => {
            let f = (t - t0) as f64 / (t1 - t0) as f64;
            Some(pose(p0).lerp(&pose(p1), f))
        }
        Some(_) => Some(pose(p0)),
        None if t > *t0 && exits.iter().any(|e| e.distance(&pose(p0)) < 1.0) => None,
        None => Some(pose(p0)),
    }
}

/// The fleet map's exits: a vehicle there has left the world.
fn exits(fleet: &Fleet) -> Vec<Pose> {
    fleet.map.exits().map(|p| p.pose).collect()
}

/// The smallest footprint gap between every two vehicles over `[from, to]`, with when it was:
/// at each pose a vehicle announced, against where each other vehicle was then
/// ([`pose_at`]).
fn pair_gaps(
    fleet: &Fleet,
    tracks: &Tracks,
    from: u64,
    to: u64,
) -> BTreeMap<(String, String), (f64, u64)> {
    let fp: Footprint = fleet.vehicle.footprint;
    let exits = exits(fleet);
    let mut out: BTreeMap<(String, String), (f64, u64)> = BTreeMap::new();
    for (id, track) in tracks {
        for (t, p) in track.iter().filter(|(t, _)| (from..=to).contains(t)) {
            for other in tracks.keys().filter(|o| *o != id) {
                let Some(q) = pose_at(tracks, &exits, other, *t) else {
                    continue;
                };
                let gap = footprint_gap(&fp, &pose(p), &fp, &q);
                let key = if id < other {
                    (id.clone(), other.clone())
                } else {
                    (other.clone(), id.clone())
                };
                let e = out.entry(key).or_insert((f64::INFINITY, *t));
                if gap < e.0 {
                    *e = (gap, *t);
                }
            }
        }
    }
    out
}

// ------------------------------------------------------------------------------------------
// The observer on the site router

/// What the site router saw, each with when (µs since the epoch).
#[derive(Default)]
struct Seen {
    poses: Vec<(u64, cape_protocol::Pose)>,
    /// Liveliness: the vehicle, and whether its token appeared (true) or went.
    alive: Vec<(u64, String, bool)>,
    sessions: Vec<(u64, SessionMsg)>,
}

impl Seen {
    fn is_alive(&self, id: &str) -> bool {
        self.alive
            .iter()
            .rev()
            .find(|(_, i, _)| i == id)
            .is_some_and(|(_, _, up)| *up)
    }

    /// When `id`'s token appeared (`up`) or went after `after`.
    fn liveliness(&self, id: &str, up: bool, after: u64) -> Option<u64> {
        self.alive
            .iter()
            .find(|(t, i, u)| *t >= after && i == id && *u == up)
            .map(|(t, _, _)| *t)
    }

    /// When the site router last heard `id` at its goal, if its latest pose is there.
    fn at_goal(&self, fleet: &Fleet, id: &str) -> Option<u64> {
        let goal = fleet.agent(id)?.goal_pose;
        let (t, p) = self.poses.iter().rev().find(|(_, p)| p.id.as_str() == id)?;
        (pose(p).distance(&goal) < 1.0).then_some(*t)
    }

    /// When the site router last heard `id` say it is parked at its goal for good, if its
    /// latest pose says so.
    fn parked_at_goal(&self, fleet: &Fleet, id: &str) -> Option<u64> {
        let (_, p) = self.poses.iter().rev().find(|(_, p)| p.id.as_str() == id)?;
        self.at_goal(fleet, id).filter(|_| p.parked)
    }

    /// The first session message from `id` after `after`.
    fn spoke_after(&self, id: &str, after: u64) -> Option<(u64, SessionMsg)> {
        self.sessions
            .iter()
            .find(|(t, m)| *t >= after && cape_protocol::Message::sender(m).as_str() == id)
            .cloned()
    }

    /// Did `id` speak (an utterance) in any session?
    fn spoke(&self, id: &str) -> bool {
        self.sessions
            .iter()
            .any(|(_, m)| matches!(m, SessionMsg::Utterance(u) if u.id.as_str() == id))
    }
}

struct Observer {
    seen: Arc<Mutex<Seen>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Observer {
    fn new(session: &zenoh::Session, fleet: &str) -> Observer {
        let fleet = FleetId::new(fleet).expect("fleet id");
        let seen = Arc::new(Mutex::new(Seen::default()));
        let mut subs = vec![];
        let (s, f) = (seen.clone(), fleet.clone());
        subs.push(
            session
                .declare_subscriber(KeyKind::AgentPose.subscription(&fleet))
                .callback(move |sample| {
                    let t = now_us();
                    let Some(Key::AgentPose(id)) = parse_key(&f, sample.key_expr().as_str()) else {
                        return;
                    };
                    if let Ok(p) = decode::<cape_protocol::Pose>(
                        &sample.payload().to_bytes(),
                        Some(id.as_str()),
                    ) {
                        lock(&s).poses.push((t, p));
                    }
                })
                .wait()
                .expect("subscribe to poses"),
        );
        let (s, f) = (seen.clone(), fleet.clone());
        subs.push(
            session
                .declare_subscriber(KeyKind::Session.subscription(&fleet))
                .callback(move |sample| {
                    let t = now_us();
                    let Some(Key::Session(sid)) = parse_key(&f, sample.key_expr().as_str()) else {
                        return;
                    };
                    if let Ok(m) =
                        decode::<SessionMsg>(&sample.payload().to_bytes(), Some(sid.as_str()))
                    {
                        lock(&s).sessions.push((t, m));
                    }
                })
                .wait()
                .expect("subscribe to sessions"),
        );
        let (s, f) = (seen.clone(), fleet.clone());
        subs.push(
            session
                .liveliness()
                .declare_subscriber(KeyKind::AgentAlive.subscription(&fleet))
                .history(true)
                .callback(move |sample| {
                    let t = now_us();
                    if let Some(Key::AgentAlive(id)) = parse_key(&f, sample.key_expr().as_str()) {
                        let up = sample.kind() == SampleKind::Put;
                        lock(&s).alive.push((t, id.to_string(), up));
                    }
                })
                .wait()
                .expect("subscribe to liveliness"),
        );
        Observer { seen, _subs: subs }
    }

    fn with<T>(&self, f: impl FnOnce(&Seen) -> T) -> T {
        f(&lock(&self.seen))
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// µs since the Unix epoch: one clock for every process of a test (none of them is under
/// `faketime`; only an agent is).
fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

// ------------------------------------------------------------------------------------------
// A late and bursty link

/// How a proxied link delays what crosses it.
#[derive(Debug, Clone, Copy)]
struct Impairment {
    /// Every byte is held at least this long, ms.
    delay_ms: u64,
    /// And up to this much more, ms (never reordering: a byte waits for those before it).
    jitter_ms: u64,
    /// Then it waits for the next slot of this length, so bytes come in bursts, ms.
    slot_ms: u64,
}

/// Accepts on `listen` and relays each connection to `upstream`, impaired both ways.
fn start_proxy(listen: &str, upstream: &str, imp: Impairment) {
    let listener = TcpListener::bind(listen).unwrap_or_else(|e| panic!("bind {listen}: {e}"));
    let upstream = upstream.to_string();
    std::thread::spawn(move || {
        let epoch = Instant::now();
        for (n, down) in listener.incoming().enumerate() {
            let Ok(down) = down else { continue };
            let Ok(up) = TcpStream::connect(&upstream) else {
                continue;
            };
            let _ = (down.set_nodelay(true), up.set_nodelay(true));
            let seed = 2 * n as u64 + 1;
            for (from, to, seed) in [
                (down.try_clone(), up.try_clone(), seed),
                (up.try_clone(), down.try_clone(), seed + 1),
            ] {
                if let (Ok(from), Ok(to)) = (from, to) {
                    std::thread::spawn(move || relay(from, to, imp, epoch, seed));
                }
            }
        }
    });
}

/// Copies `from` to `to`, each chunk released by [`Impairment`]; ends both when either ends.
fn relay(from: TcpStream, mut to: TcpStream, imp: Impairment, epoch: Instant, seed: u64) {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let mut reader = match from.try_clone() {
        Ok(r) => r,
        Err(_) => return,
    };
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 64 * 1024];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 || tx.send((Instant::now(), buf[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut last = epoch;
    for (at, data) in rx {
        // xorshift: the jitter of this chunk.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let jitter = if imp.jitter_ms > 0 {
            rng % imp.jitter_ms
        } else {
            0
        };
        let mut release = at + Duration::from_millis(imp.delay_ms + jitter);
        if imp.slot_ms > 0 {
            let since = release.duration_since(epoch).as_millis() as u64;
            release = epoch + Duration::from_millis(since.div_ceil(imp.slot_ms) * imp.slot_ms);
        }
        release = release.max(last);
        last = release;
        if let Some(wait) = release.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if to.write_all(&data).is_err() {
            break;
        }
    }
    let _ = from.shutdown(std::net::Shutdown::Both);
    let _ = to.shutdown(std::net::Shutdown::Both);
}

// ------------------------------------------------------------------------------------------
// A vehicle host: its router, and the recorder of its vehicle's poses

fn host_main() {
    let (id, fleet) = (env("CAPE_MH_ID"), env("CAPE_MH_FLEET"));
    let fleet = FleetId::new(&fleet).expect("fleet id");
    let me = AgentId::new(&id).expect("agent id");
    let config =
        zenoh::Config::from_json5(&host_router_config(&env("CAPE_MH_UPSTREAM"))).expect("config");
    let session = zenoh::open(config).wait().expect("open the host's router");
    let file = Arc::new(Mutex::new(
        File::create(env("CAPE_MH_OUT")).expect("the track file"),
    ));
    let write = |f: &Mutex<File>, line: serde_json::Value| {
        let _ = lock(f).write_all(format!("{line}\n").as_bytes());
    };
    let f = file.clone();
    let key_id = id.clone();
    let poses = session
        .declare_subscriber(keys::pose(&fleet, &me))
        .callback(move |sample| {
            let t = now_us();
            if let Ok(p) =
                decode::<cape_protocol::Pose>(&sample.payload().to_bytes(), Some(&key_id))
            {
                write(&f, serde_json::json!({ "t_us": t, "pose": p }));
            }
        })
        .wait()
        .expect("subscribe to the vehicle's poses");
    // Runs until the scenario closes this process's standard input.
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
    drop(poses);
    let _ = session.close().wait();
}

// ------------------------------------------------------------------------------------------
// Reading the agents' logs

/// The last `n` lines of `log` stamped at or before `t` (µs since the epoch).
fn log_until(log: &str, t: u64, n: usize) -> String {
    let lines: Vec<&str> = log
        .lines()
        .take_while(|l| log_time_us(l).is_none_or(|at| at <= t))
        .collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The index of the line where the log says `peer` was lost.
fn peer_lost_line(log: &str, peer: &str) -> Option<usize> {
    let field = format!("peer={peer}");
    log.lines()
        .position(|l| l.contains("peer lost") && l.split_whitespace().any(|w| w == field))
}

/// The time a log line is stamped with (`2026-12-17T05:40:19.725462Z ...`), µs since the
/// epoch, on the clock of the process that wrote it.
fn log_time_us(line: &str) -> Option<u64> {
    let stamp = line.split_whitespace().next()?.strip_suffix('Z')?;
    let (date, time) = stamp.split_once('T')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>());
    let (y, m, day) = (d.next()?.ok()?, d.next()?.ok()?, d.next()?.ok()?);
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let mut t = hms.split(':').map(|x| x.parse::<i64>());
    let (h, min, s) = (t.next()?.ok()?, t.next()?.ok()?, t.next()?.ok()?);
    let micros: i64 = format!("{frac:0<6}").get(..6)?.parse().ok()?;
    // Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    let secs = days * 86_400 + h * 3_600 + min * 60 + s;
    u64::try_from(secs * 1_000_000 + micros).ok()
}

#[test]
fn log_stamps_are_read() {
    assert_eq!(
        log_time_us("2026-12-17T05:40:19.725462Z  INFO cape_agent::agent: agent up"),
        Some(1_797_486_019_725_462)
    );
    assert_eq!(log_time_us("1970-01-01T00:00:01Z x"), Some(1_000_000));
    assert_eq!(log_time_us("not a stamp"), None);
    let log = "2026-12-17T05:40:19.7Z  INFO cape_agent::agent: peer lost peer=car_3 left=false";
    assert_eq!(peer_lost_line(log, "car_3"), Some(0));
    assert_eq!(peer_lost_line(log, "car_30"), None);
}

#[test]
fn the_collision_check_follows_vehicles_through_their_steps() {
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fleet_configs/maps/parking_lot.toml");
    let text = MEET_FLEET.replace("{MAP}", &map.display().to_string());
    let fleet = Fleet::from_toml_str(&text, "meet.toml", Path::new(".")).expect("fleet");
    let track = |id: &str, poses: &[(u64, f64)]| -> Vec<(u64, cape_protocol::Pose)> {
        let id = AgentId::new(id).unwrap();
        poses
            .iter()
            .enumerate()
            .map(|(i, (ms, x))| {
                let p = cape_protocol::Pose::new(id.clone(), i as u64, *x, 905.0, 0.0);
                (ms * 1000, p)
            })
            .collect()
    };
    let gap = |follower: &[(u64, f64)]| {
        let mut tracks = Tracks::new();
        // car_1 drives east 150 a step; car_2 follows, announcing its poses 5 ms before
        // car_1's.
        tracks.insert(
            "car_1".into(),
            track("car_1", &[(0, 1000.0), (200, 1150.0), (400, 1300.0)]),
        );
        tracks.insert("car_2".into(), track("car_2", follower));
        pair_gaps(&fleet, &tracks, 0, u64::MAX)[&("car_1".to_string(), "car_2".to_string())].0
    };
    // At 395 ms car_2's nose (1025) is past where car_1's tail was at its last pose (925),
    // but car_1 is nearly through its step by then (tail at 1071.25): 46.25 apart.
    assert!((gap(&[(195, 650.0), (395, 800.0)]) - 46.25).abs() < 1e-6);
    // A hundred further on, car_2 is in car_1.
    assert_eq!(gap(&[(195, 650.0), (395, 900.0)]), 0.0);
}
