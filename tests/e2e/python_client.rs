//! The Python client (clients/python) against a real `omnirange run`: a Python camera driver
//! publishes one robot's frames over iceoryx2 (BGR8, 64-byte aligned rows), a Python zenoh
//! client decodes that robot's scans through the run's public endpoint, and the wire test
//! vectors are decoded by Python too. The venv (eclipse-zenoh, iceoryx2, numpy, OpenCV from
//! PyPI, pinned in clients/python/requirements.txt) is made once under target/tmp.

use super::{robot, scratch_dir, u, workspace_root};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const SCENARIO: &str = "tests/data/small_fleet.toml";
const CLIENT: &str = "clients/python";

/// A lock between test processes: a folder made atomically, removed on drop; one older than
/// ten minutes is a dead holder's and is taken over.
struct VenvLock(PathBuf);

impl VenvLock {
    fn take(path: &Path) -> Self {
        let started = Instant::now();
        while std::fs::create_dir(path).is_err() {
            let age = std::fs::metadata(path)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok());
            if age.is_some_and(|a| a > Duration::from_secs(600)) {
                let _ = std::fs::remove_dir(path);
            }
            assert!(
                started.elapsed() < Duration::from_secs(900),
                "{} held for 15 minutes",
                path.display()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        Self(path.to_owned())
    }
}

impl Drop for VenvLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// The venv's python, made (or brought up to date with requirements.txt) on first use. Two test
/// runs at once in one target folder share it safely: the check and the making hold an
/// exclusive lock (the folder `pyvenv.lockdir`), and a venv is made under a temporary name and renamed into
/// place whole, so no run sees one half made or removed under it.
pub(crate) fn python() -> PathBuf {
    static MADE: Mutex<Option<PathBuf>> = Mutex::new(None);
    let mut made = MADE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = made.as_ref() {
        return p.clone();
    }
    let requirements = workspace_root().join(CLIENT).join("requirements.txt");
    let wanted = std::fs::read_to_string(&requirements).expect("clients/python/requirements.txt");
    let tmp = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let lock = VenvLock::take(&tmp.join("pyvenv.lockdir"));
    // Versioned by its requirements: a run with other pins makes its own, never removes one
    // another run may be using.
    let digest = wanted.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    let venv = tmp.join(format!("pyvenv-{digest:016x}"));
    let python = venv.join("bin/python");
    if !python.exists() {
        let making = tmp.join(format!("pyvenv-making-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&making);
        run_ok(
            Command::new("python3").args(["-m", "venv"]).arg(&making),
            "python3 -m venv",
        );
        run_ok(
            Command::new(making.join("bin/python"))
                .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r"])
                .arg(&requirements),
            "pip install -r clients/python/requirements.txt",
        );
        std::fs::rename(&making, &venv).expect("venv into place");
    }
    drop(lock);
    *made = Some(python.clone());
    python
}

pub(crate) fn run_ok(command: &mut Command, what: &str) -> Output {
    let output = command.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        output.status.success(),
        "{what} failed:\n{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

fn example(name: &str) -> PathBuf {
    workspace_root().join(CLIENT).join("examples").join(name)
}

/// The port the run's aggregator bound for its public `--listen …:0` endpoint (no free-port
/// race: the port is chosen where it is bound, and `endpoints.json` names it).
fn bound_port(endpoints_path: &Path) -> u16 {
    let endpoints: Value =
        serde_json::from_str(&std::fs::read_to_string(endpoints_path).expect("endpoints")).expect("json");
    let listen = endpoints["listen"][0].as_str().expect("a public endpoint");
    let port = listen.rsplit(':').next().and_then(|p| p.parse().ok());
    port.filter(|&p| p != 0)
        .unwrap_or_else(|| panic!("no bound port in {listen}"))
}

fn wait_for_file(path: &Path, run: &mut Child, timeout: Duration) {
    let start = Instant::now();
    while !path.exists() {
        if let Ok(Some(status)) = run.try_wait() {
            panic!("the run exited ({status}) before writing {}", path.display());
        }
        assert!(start.elapsed() < timeout, "no {} after {timeout:?}", path.display());
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Starts `omnirange run` on the small fleet with r1's camera external.
fn start_run(scenario: &Path, out: &Path, prefix: &str, extra: &[&str]) -> Child {
    let mut args = vec![
        "--external-camera",
        "r1",
        "--iox-prefix",
        prefix,
        "--listen",
        "tcp/127.0.0.1:0",
    ];
    args.extend_from_slice(extra);
    super::spawn_run(scenario, out, &args)
}

/// r1's frames and poses, rendered by the simulator into a folder (what a camera would give).
fn render_r1(dir: &Path) {
    run_ok(
        Command::new(env!("CARGO_BIN_EXE_omnirange"))
            .args([
                "render",
                SCENARIO,
                "--robot",
                "r1",
                "--all-frames",
                "--camera-only",
                "--out",
            ])
            .arg(dir)
            .current_dir(workspace_root()),
        "omnirange render",
    );
}

/// The Python scan subscriber, started and subscribed (it says so on its first line).
fn start_subscriber(port: u16, json_out: &Path) -> Child {
    let mut child = Command::new(python())
        .arg(example("subscribe_scans.py"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--fleet",
            "small",
            "--robot",
            "r1",
        ])
        .args(["--quiet", "--max-s", "600", "--json-out"])
        .arg(json_out)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start subscribe_scans.py");
    let mut first = String::new();
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    stdout.read_line(&mut first).expect("subscriber output");
    assert!(first.starts_with("subscribed"), "subscriber said {first:?}");
    // Keep reading: a closed pipe would fail its last print.
    std::thread::spawn(move || std::io::copy(&mut stdout, &mut std::io::sink()));
    child
}

fn stop_subscriber(mut child: Child, json_out: &Path) -> Value {
    let _ = Command::new("kill").args(["-INT", &child.id().to_string()]).status();
    let status = child.wait().expect("subscriber exit");
    assert!(status.success(), "subscriber exited with {status}");
    serde_json::from_str(&std::fs::read_to_string(json_out).expect("subscriber json")).expect("json")
}

/// Waits for a run that must succeed; its summary.
/// `publish_frames.py`: r1's frames from `frames` as BGR8 with 64-byte aligned rows, to the run
/// that `endpoints` (its `run/endpoints.json`) describes.
/// The odometry pose of the last row of a rendered robot's poses CSV.
fn last_odometry(csv: &Path) -> (f64, f64, f64) {
    let text = std::fs::read_to_string(csv).unwrap_or_else(|e| panic!("{}: {e}", csv.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let last: Vec<&str> = lines.last().expect("a pose").split(',').collect();
    let field = |name: &str| -> f64 {
        let i = header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}"));
        last[i].parse().expect("a number")
    };
    (field("odometry_x_m"), field("odometry_y_m"), field("odometry_yaw_rad"))
}

fn publish_padded_bgr_frames(endpoints: &Path, frames: &Path, extra: &[&str]) -> Output {
    run_ok(
        Command::new(python())
            .arg(example("publish_frames.py"))
            .arg("--endpoints")
            .arg(endpoints)
            .args(["--robot", "r1", "--format", "bgr8", "--align", "64"])
            .args(extra)
            .arg("--images")
            .arg(frames),
        "publish_frames.py",
    )
}

#[test]
fn python_client_decodes_and_reencodes_every_wire_test_vector() {
    run_ok(
        Command::new(python())
            .args(["-m", "unittest", "discover", "-s", "tests", "-v"])
            .current_dir(workspace_root().join(CLIENT)),
        "python -m unittest (clients/python/tests)",
    );
}

#[test]
fn a_python_camera_with_padded_bgr_rows_gets_every_frame_merged_and_a_python_client_decodes_every_scan() {
    let dir = scratch_dir("python-camera");
    let frames = dir.join("frames");
    render_r1(&frames);
    let rendered = std::fs::read_dir(&frames)
        .expect("frames")
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().ends_with("_omni.png"))
        })
        .count() as u64;
    let out = dir.join("out");
    let prefix = format!("omrpy{}_", std::process::id());
    // Idle time to query the map after the last frame, before the run ends.
    let mut run = start_run(
        &workspace_root().join(SCENARIO),
        &out,
        &prefix,
        &["--external-idle-s", "15"],
    );
    let endpoints_path = out.join("run/endpoints.json");
    wait_for_file(&endpoints_path, &mut run, Duration::from_secs(180));
    let port = bound_port(&endpoints_path);
    let endpoints: Value =
        serde_json::from_str(&std::fs::read_to_string(&endpoints_path).expect("endpoints")).expect("json");
    assert_eq!(endpoints["fleet"], "small");
    assert_eq!(endpoints["iox_prefix"], prefix.as_str());
    assert_eq!(
        endpoints["external_cameras"][0]["frame_service"],
        "omnirange/small/r1/frame"
    );

    let sub_json = dir.join("scans.json");
    let subscriber = start_subscriber(port, &sub_json);
    // A glitching camera (issue 29): frame 5 with odometry x = NaN (it used to end the ranger
    // and the run), and before frame 8 an extra frame numbered 2^64 - 1 (it used to make every
    // later frame a "duplicate").
    let glitches = ["--glitch", "5:nan_odometry", "--glitch", "8:max_seq"];
    let published = publish_padded_bgr_frames(&endpoints_path, &frames, &glitches);
    let published: Value = serde_json::from_slice(&published.stdout).expect("publisher's JSON line");
    assert_eq!(u(&published["glitches_sent"]), 2, "{published}");
    let frames_published = u(&published["frames_published"]);
    assert_eq!(frames_published, rendered, "{published}");
    // Frame 5 is refused; the extra frame is ignored.
    let frames_scanned = frames_published - 1;
    let map_png = dir.join("map.png");
    let saved = run_ok(
        Command::new(python())
            .arg(example("save_map.py"))
            .args([
                "--connect",
                &format!("tcp/127.0.0.1:{port}"),
                "--fleet",
                "small",
                "--out",
            ])
            .arg(&map_png),
        "save_map.py",
    );
    let said = String::from_utf8_lossy(&saved.stdout);
    assert!(said.contains("scans merged") && !said.contains(" 0 occupied"), "{said}");
    let map = image::open(&map_png).expect("the map PNG").to_luma8();
    let occupied = map.pixels().filter(|p| p.0[0] == 0).count();
    assert!(occupied > 300, "{occupied} occupied cells in the Python client's map");

    // Strays from outside the fleet: a robot not in it, and r1's scan on r2's key; then
    // well-formed but implausible scans on r2's own key (issue 29: the pose 100 km away made
    // the aggregator abort on a 6.4 PB allocation and end the run).
    let connect = format!("tcp/127.0.0.1:{port}");
    let hostile: [(&str, &str, &str, &[&str]); 5] = [
        ("x9", "x9", "5", &[]),
        ("r1", "r2", "1", &[]),
        ("r2", "r2", "1", &["--pose", "1e5", "3", "0", "--first-seq", "900"]),
        (
            "r2",
            "r2",
            "1",
            &["--range-m", "50", "--pose", "2", "2", "0", "--first-seq", "901"],
        ),
        (
            "r2",
            "r2",
            "1",
            &["--stamp-ns", "4102444800000000000", "--first-seq", "902"],
        ),
    ];
    // The positive control of the secure test: a plausible scan of r1 (at its last pose,
    // stamped now) from a client that is not r1, on r1's key. Without --secure nothing can
    // tell it from r1's own: it is merged and shows as an unexpected extra.
    let (x, y, yaw) = last_odometry(&frames.join("r1_poses.csv"));
    let (x, y, yaw) = (x.to_string(), y.to_string(), yaw.to_string());
    let forged_r1: [&str; 6] = ["--pose", &x, &y, &yaw, "--first-seq", "900"];
    let hostile = hostile.into_iter().chain([("r1", "r1", "1", &forged_r1[..])]);
    for (robot_id, key_robot, count, extra) in hostile {
        run_ok(
            Command::new(python())
                .arg(example("publish_scans.py"))
                .args(["--connect", &connect, "--fleet", "small", "--robot", robot_id])
                .args(["--key-robot", key_robot, "--count", count])
                .args(extra),
            "publish_scans.py",
        );
    }

    let summary = super::finish(run, &out);
    assert_eq!(
        summary["refused_by_reason"]["unknown_robot"], 5,
        "{}",
        summary["refused_by_reason"]
    );
    assert_eq!(
        summary["refused_by_reason"]["wrong_key"], 1,
        "{}",
        summary["refused_by_reason"]
    );
    for reason in ["outside_area", "range_past_sensor", "from_the_future"] {
        assert_eq!(
            summary["refused_by_reason"][reason], 1,
            "{reason}: {}",
            summary["refused_by_reason"]
        );
    }
    assert_eq!((u(&summary["scans_lost"]), u(&summary["unexpected_extra"])), (0, 1));
    let r1 = robot(&summary, "r1");
    assert_eq!(r1["external_camera"], true);
    for field in ["frames_used", "scans_published"] {
        assert_eq!(u(&r1[field]), frames_scanned, "r1 {field}: {r1}");
    }
    assert_eq!(u(&r1["scans_merged"]), frames_scanned + 1, "the forged scan too: {r1}");
    assert_eq!(u(&r1["frames_rejected"]), 0, "{r1}");
    assert_eq!(u(&r1["frames_implausible"]), 1, "{r1}");
    assert_eq!(u(&r1["frames_out_of_window"]), 1, "{r1}");
    // The same frames from the simulator driver give r1 a map F1 of 0.94 (BENCHMARKS.md).
    let f1 = r1["map"]["occupied_f1"].as_f64().expect("F1");
    assert!(f1 > 0.90, "r1's map F1 {f1} with its frames from Python");

    let scans = stop_subscriber(subscriber, &sub_json);
    assert_eq!(scans["decode_errors"].as_array().map(Vec::len), Some(0), "{scans}");
    let mut seqs: Vec<u64> = scans["robots"]["r1"]["seqs"]
        .as_array()
        .expect("r1 seqs")
        .iter()
        .map(u)
        .collect();
    seqs.sort_unstable();
    let expected: Vec<u64> = (0..frames_scanned).chain([900]).collect();
    assert_eq!(seqs, expected, "every r1 scan decoded once, and the forged one");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_external_camera_without_ground_truth_fails_a_ground_truth_run_and_every_frame_is_accounted_for() {
    let dir = scratch_dir("python-no-truth");
    let frames = dir.join("frames");
    render_r1(&frames);
    std::fs::remove_file(frames.join("r1_poses.csv")).expect("poses csv");
    let text = std::fs::read_to_string(workspace_root().join(SCENARIO)).expect("scenario");
    let scenario = dir.join("ground_truth.toml");
    std::fs::write(
        &scenario,
        text.replacen("[fleet]\n", "[fleet]\nlocalisation = \"ground_truth\"\n", 1),
    )
    .expect("scenario variant");
    let out = dir.join("out");
    let prefix = format!("omrpt{}_", std::process::id());
    let mut run = start_run(&scenario, &out, &prefix, &["--pacing", "real_time"]);
    let endpoints_path = out.join("run/endpoints.json");
    wait_for_file(&endpoints_path, &mut run, Duration::from_secs(180));
    // A real camera: its own rate (the scenario's, so it starts with the trainer, seconds
    // before the first histogram), no poses (odometry 0, ground truth NaN).
    run_ok(
        Command::new(python())
            .arg(example("publish_frames.py"))
            .arg("--endpoints")
            .arg(&endpoints_path)
            .args(["--robot", "r1", "--rate-hz", "2", "--images"])
            .arg(&frames),
        "publish_frames.py",
    );
    let sent = std::fs::read_dir(&frames).expect("frames").count() as u64;
    let output = run.wait_with_output().expect("run exit");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "a ground-truth run without truth must fail: {stderr}"
    );
    assert!(stderr.contains("no ground-truth pose"), "{stderr}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary")).expect("json");
    assert_eq!(summary["errors"][0]["robot_id"], "r1", "{}", summary["errors"]);
    let r1 = robot(&summary, "r1");
    // Never silently lost: every frame was scanned or counted as arriving before the model.
    assert_eq!(u(&r1["frames_used"]) + u(&r1["frames_dropped"]), sent, "{r1}");
    assert_eq!(
        u(&r1["frames_used"]),
        u(&r1["scans_published"]) + u(&r1["frames_waiting"]),
        "{r1}"
    );
    // The frames before the model: the first few kept and scanned once it came, any more
    // never scanned (and counted).
    let (late, waiting) = (u(&r1["frames_scanned_late"]), u(&r1["frames_waiting"]));
    assert!(late + waiting > 0 && u(&r1["scans_published"]) > 0, "{r1}");
    assert!(late <= 4 && (waiting == 0 || late == 4), "{r1}"); // fleet::ranger_service::FRAMES_KEPT_FOR_MODEL
    assert_eq!(u(&r1["scans_merged"]), 0, "{r1}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_secure_run_lets_no_one_in_without_a_certificate_and_a_rangers_certificate_cannot_teach() {
    let dir = scratch_dir("python-secure");
    let frames = dir.join("frames");
    render_r1(&frames);
    let out = dir.join("out");
    let prefix = format!("omrsec{}_", std::process::id());
    // The observer records under its own read-only certificate.
    let mcap = dir.join("secure.mcap").display().to_string();
    // r1's camera is external: the run waits for it while the probe tries the fleet.
    let mut run = super::spawn_run(
        &workspace_root().join(SCENARIO),
        &out,
        &[
            "--secure",
            "--record",
            &mcap,
            "--external-camera",
            "r1",
            "--iox-prefix",
            &prefix,
            "--listen",
            "tls/127.0.0.1:0",
        ],
    );
    let endpoints_path = out.join("run/endpoints.json");
    wait_for_file(&endpoints_path, &mut run, Duration::from_secs(180));
    let endpoint = format!("tls/127.0.0.1:{}", bound_port(&endpoints_path));
    let certs = out.join("run/certs");
    let probe = run_ok(
        Command::new(python())
            .arg(workspace_root().join(CLIENT).join("tests/secure_probe.py"))
            .arg(&endpoint)
            .arg(&certs)
            .arg("small"),
        "secure_probe.py",
    );
    let probe: Value = serde_json::from_slice(&probe.stdout).expect("probe JSON");
    assert_eq!(probe["no_certificate_connected"], false, "{probe}");
    assert_eq!(
        probe["observer_map_replies"], 1,
        "the observer certificate may query the map: {probe}"
    );
    assert_eq!(probe["forged_scans_sent"], 3, "{probe}");
    publish_padded_bgr_frames(&endpoints_path, &frames, &[]);
    let summary = super::finish(run, &out);
    assert_eq!(summary["no_scan_lost"], true, "{summary}");
    // r2's certificate publishing on robot/r1/scan: refused by the access control (the plain
    // run of the test above merges such a scan as an unexpected extra).
    assert_eq!(u(&summary["unexpected_extra"]), 0, "{summary}");
    let read = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(format!("run/{name}.report.json"))).expect(name))
            .expect("json")
    };
    let trainer = read("trainer-t1");
    for id in ["r1", "r2"] {
        let ranger = read(&format!("ranger-{id}"));
        assert_eq!(
            ranger["last_histogram_version"], trainer["histogram_version"],
            "{id} never adopted the forged histogram: {ranger}"
        );
        assert!(u(&ranger["scans_published"]) > 0, "{id}");
    }
    let observer = read("observer");
    assert_eq!(
        u(&observer["messages"]["RangeScan"]),
        u(&summary["scans_merged"]),
        "the observer's certificate reads every scan: {observer}"
    );
    assert!(u(&observer["messages"]["MapUpdate"]) > 0, "{observer}");
    assert!(u(&observer["messages"]["HistogramUpdate"]) > 0, "{observer}");
    let _ = std::fs::remove_dir_all(&dir);
}
