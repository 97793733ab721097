//! One pipeline on two hosts (`[hosts]`, `sarex run FILE --host NAME`), both on this machine
//! over Zenoh on loopback: the placement's diagnostics, the episode of one host, a host lost
//! and back, a host that never comes.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Scratch, assert_clean, p, sarex, signal, wait_bounded, wait_or_stop};
use crate::explore::{in_process_actions, recorded_actions};
use crate::pipeline_run::pipeline;

/// Two hosts' runs waited for (at most 300 s each, stopped past it: [`wait_or_stop`]) before
/// either is judged: each must succeed in time and leave nothing behind ([`assert_clean`]),
/// and a failure shows what both said. Their stdout and stderr, in order.
fn both_to_success(runs: [(Child, &Path, &str); 2]) -> [(String, String); 2] {
    let outputs = runs.map(|(child, dir, what)| {
        let pid = child.id();
        let (out, overstayed) = wait_or_stop(child, Duration::from_secs(300));
        let text = |bytes: &[u8]| String::from_utf8_lossy(bytes).into_owned();
        (
            (out.status.success(), overstayed),
            text(&out.stdout),
            text(&out.stderr),
            dir,
            pid,
            what,
        )
    });
    let all: String = outputs
        .iter()
        .map(|(_, stdout, stderr, _, _, what)| format!("--- {what}:\n{stdout}\n{stderr}\n"))
        .collect();
    for ((success, overstayed), _, _, _, _, what) in &outputs {
        assert!(!overstayed, "{what} did not finish within 300 s (stopped)\n{all}");
        assert!(success, "{what} failed\n{all}");
    }
    outputs.map(|(_, stdout, stderr, dir, pid, _)| {
        assert_clean(dir, pid);
        (stdout, stderr)
    })
}

/// Kills a host's `sarex run` (SIGKILL: its stages die with it), waits for it, then lets its
/// Zenoh lease run out before the caller starts that host again; its pid.
fn kill_run(run: Child) -> u32 {
    let pid = run.id();
    signal(pid, rustix::process::Signal::KILL);
    let killed = wait_bounded(run, Duration::from_secs(10));
    assert!(!killed.status.success());
    std::thread::sleep(Duration::from_secs(2));
    pid
}

/// Two free loopback ports (bound, read, released).
fn free_ports() -> (u16, u16) {
    let a = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let b = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    (a.local_addr().unwrap().port(), b.local_addr().unwrap().port())
}

/// `pipelines/two-hosts.toml` written into `dir` with ports of its own (tests run side by
/// side) and the bundled models found from there.
fn two_hosts_file(dir: &Scratch) -> PathBuf {
    let (robot, workstation) = free_ports();
    let models = pipeline("models");
    let text = std::fs::read_to_string(pipeline("two-hosts.toml"))
        .unwrap()
        .replace("127.0.0.1:7447", &format!("127.0.0.1:{robot}"))
        .replace("127.0.0.1:7448", &format!("127.0.0.1:{workstation}"))
        .replace("\"models/", &format!("\"{}/", models.display()));
    dir.write("two-hosts.toml", &text)
}

/// `sarex run FILE --host HOST --headless --run-dir DIR ARGS`, its output piped.
fn host_run(file: &Path, host: &str, run_dir: &Path, args: &[&str]) -> Child {
    host_command(file, host, run_dir, args).spawn().unwrap()
}

fn host_command(file: &Path, host: &str, run_dir: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_sarex"));
    command
        .arg("run")
        .arg(file)
        .args(["--host", host, "--headless", "--run-dir", p(run_dir)])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

#[test]
fn the_placement_is_checked_with_located_diagnostics() {
    let dir = Scratch::new();
    let good = std::fs::read_to_string(pipeline("two-hosts.toml")).unwrap();
    let models = pipeline("models");
    let good = good.replace("\"models/", &format!("\"{}/", models.display()));
    let cases = [
        // a stage on a host the file does not declare
        (
            good.replacen("host = \"workstation\"", "host = \"workstaton\"", 1),
            "stage `adapter` is placed on host `workstaton`, which [hosts] does not declare",
            "did you mean `workstation`",
        ),
        // a host no stage runs on
        (
            good.replace("host = \"workstation\"", "host = \"robot\""),
            "host `workstation` runs no stage",
            "[hosts.workstation]",
        ),
        // endpoints that do not parse
        (
            good.replace("tcp/127.0.0.1:7448", "tcp/127.0.0.1:74480"),
            "endpoint `tcp/127.0.0.1:74480` in `listen` of [hosts.workstation] does not parse",
            "port `74480` is not a number from 0 to 65535",
        ),
        (
            good.replace(
                "tcp/127.0.0.1:7447\"]\n\n[hosts.w",
                "quic/127.0.0.1:7447\"]\n\n[hosts.w",
            ),
            "endpoint `quic/127.0.0.1:7447` in `listen` of [hosts.robot] does not parse",
            "protocol `quic`",
        ),
        // a stage with no host among placed ones
        (
            good.replacen("host = \"robot\"\n", "", 1),
            "missing `host` in [stages.sensor]",
            "`robot`, `workstation`",
        ),
    ];
    for (i, (text, message, hint)) in cases.iter().enumerate() {
        assert_ne!(text, &good, "case {i} changed the file");
        let file = dir.write(&format!("case{i}.toml"), text);
        let out = sarex(["check", p(&file)]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "case {i} accepted");
        assert!(stderr.contains(message), "case {i}: {stderr}");
        assert!(stderr.contains(hint), "case {i}: {stderr}");
        // located: file:line:column
        assert!(
            stderr.contains(&format!("case{i}.toml:")),
            "case {i} is located: {stderr}"
        );
    }
    let file = dir.write("good.toml", &good);
    let out = sarex(["check", p(&file)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The default episode on two hosts — sensor and policy on `robot`, perception and value maps
/// on `workstation` — takes the actions of the same seed's episode on one, frame by frame;
/// the workstation's profile shows the bridged hops as their own rows.
#[test]
fn two_hosts_take_the_actions_of_one_host_frame_by_frame() {
    let dir = Scratch::new();
    let seed = 3u64;
    let one_host = in_process_actions(&dir, seed);
    let _cores = crate::common::recording();
    let file = two_hosts_file(&dir);
    let recording = dir.path("robot.mcap");
    let (robot_dir, workstation_dir) = (dir.path("robot"), dir.path("workstation"));
    let s = seed.to_string();
    let robot = host_run(
        &file,
        "robot",
        &robot_dir,
        &[
            "--seed",
            &s,
            "--record",
            p(&recording),
            "--topics",
            "policy.action",
        ],
    );
    let bridged = dir.path("workstation.mcap");
    let workstation = host_run(
        &file,
        "workstation",
        &workstation_dir,
        &["--seed", &s, "--profile", "--record", p(&bridged)],
    );
    let [(robot_out, _), (workstation_out, workstation_err)] = both_to_success([
        (robot, &robot_dir, "the robot's run"),
        (workstation, &workstation_dir, "the workstation's run"),
    ]);
    assert_eq!(recorded_actions(&dir, &recording), one_host);
    // The workstation's recording holds the topics bridged into it, as the robot sent them.
    let info = crate::common::sarex_ok(["info", p(&bridged)]);
    for topic in [
        "sensor.depth",
        "sensor.segmentation",
        "sensor.map",
        "valuemap.basis",
        "semantic.state",
    ] {
        assert!(
            info.contains(topic),
            "{topic} recorded on the workstation: {info}"
        );
    }
    assert!(
        !info.contains("policy.action"),
        "the robot's own topic is not bridged: {info}"
    );
    // The link's rows: every crossing topic carried, none lost.
    for (out, topic, arrow) in [
        (&robot_out, "sensor.depth", "→ workstation"),
        (&robot_out, "valuemap.basis", "← workstation"),
        (&workstation_out, "sensor.segmentation", "← robot"),
        (&workstation_out, "valuemap.basis", "→ robot"),
    ] {
        let row = out
            .lines()
            .find(|l| l.contains(topic) && l.contains(arrow) && !l.contains("[link]"))
            .unwrap_or_else(|| panic!("no link row for {topic} {arrow}:\n{out}"));
        let columns: Vec<&str> = row.split_whitespace().collect();
        let at = columns.iter().position(|c| *c == "→" || *c == "←").unwrap();
        let samples: u64 = columns[at + 2].parse().unwrap();
        let lost: u64 = columns[at + 4].parse().unwrap();
        assert!(samples as usize >= one_host.len() - 1, "{row}");
        assert_eq!(lost, 0, "{row}");
    }
    assert!(
        robot_out.contains("host `workstation` shares this machine"),
        "{robot_out}"
    );
    assert!(
        workstation_out.contains("host `robot` ended: "),
        "the workstation ends with the robot's episode: {workstation_out}"
    );
    assert!(
        workstation_out.contains("sensor → adapter (zenoh)"),
        "the bridged hop has its own row: {workstation_out}"
    );
    assert!(
        !workstation_err.contains("is gone"),
        "an ended run is not an outage: {workstation_err}"
    );
    // The same profile offline, from the workstation's recording.
    let offline = crate::common::sarex_ok(["profile", p(&bridged)]);
    assert!(
        offline.contains("sensor → adapter (zenoh)"),
        "the recording's profile keeps the bridged hop's row: {offline}"
    );
}

/// The workstation's run killed mid-episode (its launcher, SIGKILL: its stages follow) and
/// started again: the realtime episode goes on and completes, the outage said and reported,
/// nothing of either workstation run left. The robot poses as another machine (a boot id of
/// its own), so the two estimate each other's clock: the offset of one clock from itself,
/// within the estimate's own bound.
#[test]
fn a_workstation_killed_mid_episode_is_back_and_the_episode_completes() {
    let dir = Scratch::new();
    let file = two_hosts_file(&dir);
    let (robot_dir, first_dir, second_dir) = (dir.path("robot"), dir.path("first"), dir.path("second"));
    let realtime = ["--set", "sensor.clock=\"realtime\"", "--max-steps", "300"];
    let robot = host_command(&file, "robot", &robot_dir, &realtime)
        .env("SAREX_LINK_BOOT_ID", "another-machine")
        .spawn()
        .unwrap();
    let first = host_run(&file, "workstation", &first_dir, &realtime);
    // Once the robot's policy has acted on the workstation's value maps for a while.
    wait_for_frame(&robot_dir, 60);
    let first_pid = kill_run(first);
    let second = host_run(&file, "workstation", &second_dir, &realtime);
    let [(robot_out, robot_err), (second_out, _)] = both_to_success([
        (robot, &robot_dir, "the robot's run"),
        (second, &second_dir, "the second workstation run"),
    ]);
    let carried = depth_frames_from_the_robot(&second_out);
    assert!(
        carried.is_some_and(|n| n > 0),
        "the second workstation run took frames from the robot: {second_out}"
    );
    assert_outage_said("workstation", true, &robot_out, &robot_err);
    let said = "host `workstation` is another machine: its clock is ";
    let estimate = robot_out
        .lines()
        .find_map(|l| l.split_once(said).map(|(_, rest)| rest.to_owned()))
        .unwrap_or_else(|| panic!("no clock estimate in the summary: {robot_out}"));
    let number = |text: &str| -> f64 {
        let digits: String = text
            .trim_start()
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == '-' || *c == '+')
            .collect();
        digits.parse().unwrap_or_else(|_| panic!("a number in {text:?}"))
    };
    let offset_ms = number(&estimate);
    let bound_ms = number(estimate.split_once('±').unwrap().1);
    assert!(offset_ms.abs() <= bound_ms + 0.001, "{estimate}");
    // The killed run's stages died with it, and the second run removed its shared memory.
    assert_clean(&first_dir, first_pid);
}

#[test]
fn a_workstation_unreachable_for_a_while_is_said_gone_and_back_and_the_episode_completes() {
    // A partition without a death: the workstation's run (its Zenoh session) stopped for 3 s,
    // three leases, while its stages run on; then it answers again.
    let dir = Scratch::new();
    let file = two_hosts_file(&dir);
    let (robot_dir, workstation_dir) = (dir.path("robot"), dir.path("workstation"));
    let realtime = ["--set", "sensor.clock=\"realtime\"", "--max-steps", "300"];
    let robot = host_run(&file, "robot", &robot_dir, &realtime);
    let workstation = host_run(&file, "workstation", &workstation_dir, &realtime);
    let workstation_pid = workstation.id();
    wait_for_frame(&robot_dir, 60);
    signal(workstation_pid, rustix::process::Signal::STOP);
    std::thread::sleep(Duration::from_secs(3));
    signal(workstation_pid, rustix::process::Signal::CONT);
    let [(robot_out, robot_err), (workstation_out, _)] = both_to_success([
        (robot, &robot_dir, "the robot's run"),
        (workstation, &workstation_dir, "the workstation's run"),
    ]);
    assert_outage_said("workstation", false, &robot_out, &robot_err);
    // Frames flowed to the workstation after the outage too: more than the 60 before it.
    let carried = depth_frames_from_the_robot(&workstation_out);
    assert!(
        carried.is_some_and(|n| n > 150),
        "the workstation took the robot's frames after the outage: {workstation_out}"
    );
}

#[test]
fn a_robot_killed_and_started_again_runs_its_episode_with_the_same_workstation() {
    // The source's host killed mid-episode (its stages die with it) and a new robot run started:
    // the workstation says it gone and back as a new run, takes the new run's frames to its
    // episode's end, and that end is no outage.
    let dir = Scratch::new();
    let file = two_hosts_file(&dir);
    let (workstation_dir, first_dir, second_dir) =
        (dir.path("workstation"), dir.path("first"), dir.path("second"));
    let realtime = ["--set", "sensor.clock=\"realtime\"", "--max-steps", "300"];
    let workstation = host_run(&file, "workstation", &workstation_dir, &realtime);
    let first = host_run(&file, "robot", &first_dir, &realtime);
    wait_for_frame(&first_dir, 60);
    let first_pid = kill_run(first);
    let second = host_run(&file, "robot", &second_dir, &realtime);
    let [_, (workstation_out, workstation_err)] = both_to_success([
        (second, &second_dir, "the second robot run"),
        (workstation, &workstation_dir, "the workstation's run"),
    ]);
    assert_outage_said("robot", true, &workstation_out, &workstation_err);
    assert!(
        workstation_out.contains("host `robot` ended: "),
        "the workstation ends with the second robot's episode: {workstation_out}"
    );
    let outages: Vec<&str> = workstation_out
        .lines()
        .filter(|l| l.contains("host `robot` w"))
        .collect();
    assert_eq!(outages.len(), 1, "one outage, the kill's: {workstation_out}");
    assert!(outages[0].contains("was gone"), "{workstation_out}");
    assert!(
        !workstation_out.contains("did not come back"),
        "{workstation_out}"
    );
    // The killed run's stages died with it, and the second run removed its shared memory.
    assert_clean(&first_dir, first_pid);
}

/// A run's output says host `host` went (stderr), came back (stderr) — as a new run of that
/// host, or as the same run — and the summary lists the outage.
fn assert_outage_said(host: &str, new_run: bool, stdout: &str, stderr: &str) {
    assert!(stderr.contains(&format!("host `{host}` is gone")), "{stderr}");
    let back = format!("host `{host}` is back after");
    let back = stderr
        .lines()
        .find(|l| l.contains(&back))
        .unwrap_or_else(|| panic!("{stderr}"));
    assert_eq!(
        back.contains("as a new run: its stages start afresh"),
        new_run,
        "{back}"
    );
    let outage = format!("host `{host}` was gone");
    let outage = stdout.lines().find(|l| l.contains(&outage));
    let outage = outage.unwrap_or_else(|| panic!("the outage is in the summary: {stdout}"));
    assert_eq!(
        outage.ends_with("and came back as a new run"),
        new_run,
        "{outage}"
    );
}

/// The samples of `sensor.depth` a workstation's summary says its link took from the robot.
fn depth_frames_from_the_robot(summary: &str) -> Option<u64> {
    let row = summary
        .lines()
        .find(|l| l.contains("sensor.depth") && l.contains("← robot") && !l.contains("[link]"))?;
    row.split_whitespace()
        .skip_while(|c| *c != "←")
        .nth(2)?
        .parse()
        .ok()
}

/// The sensor's frame in a run directory reaches `frame` (its restart state says it).
fn wait_for_frame(run_dir: &Path, frame: u64) {
    let resume = run_dir.join("sensor.resume.json");
    let start = Instant::now();
    loop {
        let now: Option<u64> = std::fs::read(&resume)
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|v| v["frame"].as_u64());
        if now.is_some_and(|f| f >= frame) {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the sensor never reached frame {frame}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_host_that_never_comes_up_fails_after_the_wait_naming_it() {
    let dir = Scratch::new();
    let file = two_hosts_file(&dir);
    let run_dir = dir.path("robot");
    let started = Instant::now();
    let robot = host_run(&file, "robot", &run_dir, &["--wait-for-hosts", "1.5"]);
    let pid = robot.id();
    let out = wait_bounded(robot, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("host `workstation` did not come up within 1.5 s"),
        "{stderr}"
    );
    assert!(started.elapsed() >= Duration::from_millis(1500));
    assert_clean(&run_dir, pid);
    // Without --host, a placed pipeline names its hosts.
    let out = sarex(["run", p(&file), "--headless"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("--host NAME"), "{stderr}");
    assert!(stderr.contains("`robot`, `workstation`"), "{stderr}");
}

/// The robot's run of a two-host file in `dir`, to wait for its peer for longer than a test
/// lasts: the command, the file, the run directory.
fn waiting_robot(dir: &Scratch) -> (Command, PathBuf, PathBuf) {
    let file = two_hosts_file(dir);
    let run_dir = dir.path("robot");
    let command = host_command(&file, "robot", &run_dir, &["--wait-for-hosts", "600"]);
    (command, file, run_dir)
}

/// A host's run waiting for its peer (for longer than the test lasts), stopped by SIGTERM as a
/// user stops it once its Zenoh session is open: its output.
fn a_waiting_host() -> std::process::Output {
    let dir = Scratch::new();
    let (mut command, file, run_dir) = waiting_robot(&dir);
    let robot = command.spawn().unwrap();
    let pid = robot.id();
    // (its session is open once it listens on its endpoint)
    let text = std::fs::read_to_string(&file).unwrap();
    let placed: toml::Table = toml::from_str(&text).unwrap();
    let listen = placed["hosts"]["robot"]["listen"][0].as_str().unwrap();
    let endpoint = listen.strip_prefix("tcp/").unwrap().to_owned();
    let deadline = Instant::now() + Duration::from_secs(15);
    while Instant::now() < deadline && std::net::TcpStream::connect(&endpoint).is_err() {
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(pid, rustix::process::Signal::TERM);
    // (stopped by the signal, not by the end of its 600 s wait)
    let out = wait_bounded(robot, Duration::from_secs(60));
    assert_clean(&run_dir, pid);
    out
}

#[test]
fn a_host_waiting_for_its_peers_stops_when_the_user_stops_it() {
    let out = a_waiting_host();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("interrupted while waiting for host `workstation`"),
        "{stderr}"
    );
}

#[test]
fn a_zenoh_runtime_layout_zenoh_cannot_read_is_refused_with_its_place() {
    let dir = Scratch::new();
    let (mut command, _, run_dir) = waiting_robot(&dir);
    command.env("ZENOH_RUNTIME", "(rx: (worker_threads: two))");
    let robot = command.spawn().unwrap();
    let pid = robot.id();
    let out = wait_bounded(robot, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("ZENOH_RUNTIME"), "{stderr}");
    assert!(stderr.contains("line 1, column 22"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_clean(&run_dir, pid);
}

/// Hosts started with different settings would run two episodes: both refuse, saying why.
#[test]
fn hosts_with_different_seeds_refuse_to_run_one_episode() {
    let dir = Scratch::new();
    let file = two_hosts_file(&dir);
    let (robot_dir, workstation_dir) = (dir.path("robot"), dir.path("workstation"));
    let robot = host_run(
        &file,
        "robot",
        &robot_dir,
        &["--seed", "3", "--wait-for-hosts", "10"],
    );
    let workstation = host_run(
        &file,
        "workstation",
        &workstation_dir,
        &["--seed", "4", "--wait-for-hosts", "10"],
    );
    for (child, run_dir, other) in [
        (robot, &robot_dir, "workstation"),
        (workstation, &workstation_dir, "robot"),
    ] {
        let pid = child.id();
        let out = wait_bounded(child, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{stderr}");
        assert!(
            stderr.contains(&format!(
                "host `{other}` runs pipeline `two-hosts` with other settings"
            )),
            "{stderr}"
        );
        assert_clean(run_dir, pid);
    }
}

/// `realtime-two-hosts.toml` is `realtime.toml` placed as `two-hosts.toml` places the default
/// loop: the same run settings, stages, parameters and inputs, so `sarex bench pipeline
/// --zenoh` compares the placement alone.
#[test]
fn the_split_realtime_pipeline_is_the_realtime_pipeline_placed() {
    let load =
        |name: &str| sarex_pipeline::load(pipeline(name)).unwrap_or_else(|d| panic!("{}", d.render(false)));
    let (one, two, placed) = (
        load("realtime.toml"),
        load("realtime-two-hosts.toml"),
        load("two-hosts.toml"),
    );
    assert_eq!(
        (one.max_steps, one.wall_time_s, one.seed),
        (two.max_steps, two.wall_time_s, two.seed)
    );
    assert_eq!(one.stages.len(), two.stages.len());
    for (a, b) in one.stages.iter().zip(&two.stages) {
        assert_eq!(
            (&a.name, &a.kind, &a.params),
            (&b.name, &b.kind, &b.params),
            "stage `{}`",
            a.name
        );
        let inputs = |s: &sarex_pipeline::Stage| -> Vec<(String, String)> {
            s.inputs
                .iter()
                .map(|i| (i.name.clone(), i.service_name()))
                .collect()
        };
        assert_eq!(inputs(a), inputs(b), "stage `{}`", a.name);
        assert_eq!(a.host, None);
        let like = placed.stage(&a.name).expect("the same stages as two-hosts.toml");
        assert_eq!(b.host, like.host, "stage `{}`", a.name);
    }
    let ports = |p: &sarex_pipeline::Pipeline| -> Vec<String> {
        p.hosts.iter().flat_map(|h| h.listen.clone()).collect()
    };
    assert!(
        ports(&two).iter().all(|e| !ports(&placed).contains(e)),
        "both placed files can run at once"
    );
}
