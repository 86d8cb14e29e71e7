//! The README's options, end to end: each run through the binary on a
//! short simulated session, and each checked for the effect it promises
//! (not only that it parses).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-options-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn ballrig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(args)
        .output()
        .expect("ballrig runs")
}

/// `ballrig info PATH --json -`.
fn info(path: &Path) -> serde_json::Value {
    let o = ballrig(&["info", path.to_str().unwrap(), "--json", "-"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// A 3-shot session, made once per test process.
fn session() -> &'static Path {
    static S: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        let p = tmp("three.mcap");
        let o = ballrig(&[
            "simulate",
            "--shots",
            "3",
            "--seed",
            "11",
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        p
    })
}

/// `ballrig replay SESSION --fast --json - ARGS`: exit code and results.
fn replay(args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let s = session().to_str().unwrap();
    let o = ballrig(&[&["replay", s, "--fast", "--quiet", "--json", "-"], args].concat());
    let v = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&o.stderr)));
    (o.status.code(), v)
}

#[test]
fn exclude_camera_leaves_its_detections_out() {
    let (code, all) = replay(&[]);
    assert_eq!(code, Some(0));
    let (code, without) = replay(&["--exclude-camera", "3"]);
    assert_eq!(code, Some(0));
    let received = |v: &serde_json::Value| v["detections"]["received"].as_u64().unwrap();
    let cam3 = all["camera_residuals_px"]["3"]["received"]
        .as_u64()
        .unwrap();
    assert!(cam3 > 100, "camera 3 sees the shots: {cam3}");
    // Received by the rig, then left out before the tracker: counted.
    assert_eq!(without["excluded"].as_u64().unwrap(), cam3);
    assert_eq!(received(&without), received(&all));
    let used = |v: &serde_json::Value| v["detections"]["used"].as_u64().unwrap();
    assert!(used(&without) < used(&all));
    assert!(
        without["camera_residuals_px"].get("3").is_none(),
        "no residuals for camera 3"
    );
    assert_eq!(all["excluded"], 0);
}

#[test]
fn the_baselines_measurement_and_pairing_window_change_what_they_use() {
    let rmse = |v: &serde_json::Value| v["landing_rmse_m"].clone();
    let (c1, pairs) = replay(&["--estimator", "ekf"]);
    let (c2, pixels) = replay(&["--estimator", "ekf", "--baseline-measurement", "pixels"]);
    let (c3, narrow) = replay(&["--estimator", "ekf", "--pairing-window", "1ms"]);
    assert_eq!((c1, c2, c3), (Some(0), Some(0), Some(0)));
    for v in [&pairs, &pixels, &narrow] {
        assert_eq!(v["estimator"], "ekf");
        assert!(
            v["landing_rmse_m"]["first"]["mean"][3].as_f64().is_some(),
            "scored"
        );
    }
    assert_ne!(rmse(&pairs), rmse(&pixels), "pixels are not pairs");
    assert_ne!(
        rmse(&pairs),
        rmse(&narrow),
        "a 1 ms window pairs fewer detections"
    );
}

#[test]
fn an_injected_stall_from_the_command_line_misses_deadlines() {
    let s = session().to_str().unwrap();
    let o = ballrig(&[
        "replay",
        s,
        "--quiet",
        "--rate",
        "4",
        "--inject-stall",
        "2s:60ms",
        "--budget",
        "5ms",
        "--json",
        "-",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // At 4x a 60 ms stall 2 s in holds the detections of 240 ms of the
    // session past their 5 ms deadline: measured 144 misses.
    let misses = v["deadline_misses"].as_u64().unwrap();
    assert!(misses >= 50, "{misses} deadline misses");
    let e2e_max = v["latency_us"]["end_to_end"]["max"].as_f64().unwrap();
    assert!(e2e_max > 55_000.0, "end to end max {e2e_max} us");
}

#[test]
fn info_dump_to_standard_output_is_one_json_line_per_message() {
    let s = session().to_str().unwrap();
    let o = ballrig(&["info", s, "--dump", "-"]);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with('{')).collect();
    for l in &lines {
        serde_json::from_str::<serde_json::Value>(l).expect("a JSON line");
    }
    let v = info(session());
    let messages: u64 = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c[2].as_u64().unwrap())
        .sum();
    assert_eq!(lines.len() as u64, messages);
}

/// Two detections of one camera and its generic calibration JSON, the
/// inputs of `import csv --format generic`.
fn generic_inputs(name: &str) -> (PathBuf, PathBuf) {
    let csv = tmp(&format!("{name}.csv"));
    std::fs::write(
        &csv,
        "time,camera,u,v\n0.001,0,640.5,512.25\n0.008,0,600,500\n",
    )
    .unwrap();
    let cal = tmp(&format!("{name}-cal.json"));
    std::fs::write(
        &cal,
        r#"{"cameras": [{"id": 0, "width": 1280, "height": 1024, "K": [1000,0,640, 0,1000,512, 0,0,1], "d": [0.01,0,0,0,0], "world_T_camera": [0,0,1,-18, -1,0,0,0, 0,-1,0,5.5, 0,0,0,1]}]}"#,
    )
    .unwrap();
    (csv, cal)
}

#[test]
fn import_csv_generic_with_a_ground_height_records_it() {
    let (csv, cal) = generic_inputs("generic");
    let out = tmp("generic.mcap");
    let o = ballrig(&[
        "import",
        "csv",
        csv.to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
        "--format",
        "generic",
        "--ground-z",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v = info(&out);
    assert_eq!(v["metadata"]["ground_z"], "0.5");
    assert_eq!(v["cameras"]["0"]["detections"], 2);
}

fn det(v: &serde_json::Value, k: &str) -> u64 {
    v["detections"][k].as_u64().unwrap()
}

/// The injected network's options, each with the effect it names on the
/// 3-shot session (4,267 detections). Measured at net seed 1: 443 lost at
/// `--loss 0.1`, 447 duplicates at `--duplicate 0.1`, 0 late at `--reorder
/// 0.2` (held 5 ms, inside the 10 ms reorder window) and 810 late at
/// `--reorder-delay 30ms`, 3 late at `--jitter 3ms`, 449 lost at net seed 2.
#[test]
fn the_network_options_lose_duplicate_reorder_and_jitter_as_asked() {
    let (_, clean) = replay(&[]);
    let sent = det(&clean, "received");
    assert!(sent > 4000, "{sent}");
    assert_eq!(det(&clean, "late") + det(&clean, "lost_in_network"), 0);
    // Binomial at 10 %: 427 +- 20; bounds +-4 sigma.
    let tenth = |n: u64| (sent * 8 / 100..=sent * 12 / 100).contains(&n);
    let (_, lossy) = replay(&["--loss", "0.1"]);
    let lost = det(&lossy, "lost_in_network");
    assert!(tenth(lost), "{lost} of {sent} lost");
    assert_eq!(det(&lossy, "received") + lost, sent);
    // The same seed gives the same run; another seed another one.
    let (_, again) = replay(&["--loss", "0.1", "--net-seed", "1"]);
    assert_eq!(again["landing_rmse_m"], lossy["landing_rmse_m"]);
    assert_eq!(det(&again, "lost_in_network"), lost);
    let (_, other) = replay(&["--loss", "0.1", "--net-seed", "2"]);
    assert_ne!(det(&other, "lost_in_network"), lost);
    // Duplicates are received, counted and dropped: the estimates are the
    // clean run's.
    let (_, dup) = replay(&["--duplicate", "0.1"]);
    let dups = det(&dup, "duplicates");
    assert!(tenth(dups), "{dups} duplicates");
    assert_eq!(det(&dup, "received"), sent + dups);
    assert_eq!(dup["landing_rmse_m"], clean["landing_rmse_m"]);
    // Reordered by 5 ms: placed, none late, but a different arrival order.
    let (_, held) = replay(&["--reorder", "0.2"]);
    assert_eq!(det(&held, "late"), 0);
    assert_ne!(held["landing_rmse_m"], clean["landing_rmse_m"]);
    // By 30 ms, past the reorder window: about a fifth arrive too late.
    let (_, beyond) = replay(&["--reorder", "0.2", "--reorder-delay", "30ms"]);
    let late = det(&beyond, "late");
    assert!(late > sent / 10 && late < sent / 4, "{late} late");
    let (_, jittered) = replay(&["--jitter", "3ms"]);
    assert_ne!(jittered["landing_rmse_m"], clean["landing_rmse_m"]);
}

/// `--cores A,B` puts the replayer on A and the tracker on B, and the run
/// says where the kernel put them.
#[test]
fn cores_pin_the_replayer_and_the_tracker_where_asked() {
    let s = session().to_str().unwrap();
    let o = ballrig(&[
        "replay", s, "--quiet", "--rate", "8", "--cores", "1,0", "--json", "-",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("replayer on 1 (asked 1") && err.contains("tracker on 0 (asked 0)"),
        "{err}"
    );
    let o = ballrig(&["replay", s, "--quiet", "--rate", "8", "--cores", "1"]);
    assert_eq!(o.status.code(), Some(2), "one core is refused");
}

/// `--spin-prior label|tcn` from the command line, and `--tcn-model FILE`:
/// the committed model given as a file is the built-in one (the same
/// estimates); a file that is not a model is refused naming it.
#[test]
fn spin_priors_and_a_tcn_model_from_a_file() {
    let (_, none) = replay(&[]);
    assert_eq!(none["spin_prior"], "none");
    assert!(none["spin_prior_rmse_hz"].is_null());
    let (_, label) = replay(&["--spin-prior", "label"]);
    assert_eq!(label["spin_prior"], "label");
    assert_ne!(label["landing_rmse_m"], none["landing_rmse_m"]);
    let (code, tcn) = replay(&["--spin-prior", "tcn"]);
    assert_eq!(code, Some(0));
    assert_eq!(tcn["spin_prior"], "tcn");
    assert!(
        tcn["spin_prior_rmse_hz"].as_f64().is_some(),
        "{}",
        tcn["tcn"]
    );
    assert!(!tcn["tcn"].is_null());
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/models/spin_tcn.onnx");
    let (_, file) = replay(&[
        "--spin-prior",
        "tcn",
        "--tcn-model",
        model.to_str().unwrap(),
    ]);
    assert_eq!(file["landing_rmse_m"], tcn["landing_rmse_m"]);
    assert_eq!(file["spin_prior_rmse_hz"], tcn["spin_prior_rmse_hz"]);
    // Not a model: refused naming the file, first its missing metadata,
    // then (with the model's metadata beside it) the ONNX itself.
    let junk = tmp("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    let s = session().to_str().unwrap();
    let refused = || {
        let o = ballrig(&[
            "replay",
            s,
            "--fast",
            "--quiet",
            "--spin-prior",
            "tcn",
            "--tcn-model",
            junk.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let err = refused();
    assert!(err.contains("junk.json (the TCN's metadata"), "{err}");
    std::fs::copy(model.with_extension("json"), junk.with_extension("json")).unwrap();
    let err = refused();
    assert!(
        err.contains("junk.onnx: tract could not load the model"),
        "{err}"
    );
}

/// `label --hitter-track N`: the simulator's hitter is pose track 1 and a
/// bystander track 2. Without the option label picks the hitter (the same
/// dataset as `--hitter-track 1`); naming the bystander gives other pose
/// windows; a track that is not there gives no window, each shot naming
/// that track. The spin labels come from the ball and do not change.
#[test]
fn label_takes_the_hitter_track_it_is_given() {
    let s = session().to_str().unwrap();
    let label = |name: &str, args: &[&str]| -> (Vec<u8>, serde_json::Value) {
        let dir = tmp(name);
        let o = ballrig(&[&["label", s, "--out", dir.to_str().unwrap()], args].concat());
        assert_eq!(
            o.status.code(),
            Some(0),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        (
            std::fs::read(dir.join("dataset.npz")).unwrap(),
            serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).unwrap()).unwrap(),
        )
    };
    let (auto, auto_j) = label("label-auto", &[]);
    let (one, _) = label("label-1", &["--hitter-track", "1"]);
    let (two, two_j) = label("label-2", &["--hitter-track", "2"]);
    let (none, none_j) = label("label-999", &["--hitter-track", "999"]);
    let labels = |j: &serde_json::Value| -> Vec<serde_json::Value> {
        j["shots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["label_hz"].clone())
            .collect()
    };
    let windowed = |j: &serde_json::Value| {
        j["shots"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["window_error"].is_null())
            .count()
    };
    assert_eq!(windowed(&auto_j), 3);
    assert_eq!(auto, one, "the default picks the hitter, track 1");
    assert_ne!(two, one, "the bystander's windows are not the hitter's");
    assert_eq!(windowed(&two_j), 3);
    assert_ne!(none, one);
    assert_eq!(windowed(&none_j), 0);
    for s in none_j["shots"].as_array().unwrap() {
        assert!(
            s["window_error"]
                .as_str()
                .unwrap()
                .contains("no pose frames of track 999"),
            "{s}"
        );
    }
    assert_eq!(labels(&two_j), labels(&auto_j));
    assert_eq!(labels(&none_j), labels(&auto_j));
}

/// `simulate`'s options, each seen in the session it writes: 4 cameras at
/// 100 Hz without distortion, one novice player, poses at 30 Hz, half the
/// in-view frames dropped, 2 % false positives, and the pixel noise in the
/// tracker's residuals. Measured (seed 3, 2 shots): dropped 42-55 % of the
/// in-view frames, false positives 1.8-2.8 % of the frames, residual medians 0.5-1.0 px at noise 0 and 3.25-3.75
/// px at noise 3.
#[test]
fn simulate_options_shape_the_session() {
    let sim = |name: &str, noise: &str, pose_rate: &str| -> (PathBuf, serde_json::Value) {
        let out = tmp(name);
        let o = ballrig(&[
            "simulate",
            "--shots",
            "2",
            "--seed",
            "3",
            "--cameras",
            "4",
            "--players",
            "1",
            "--profile",
            "novice",
            "--pixel-noise",
            noise,
            "--dropout",
            "0.5,0.5",
            "--false-positives",
            "0.02,0.02",
            "--rate",
            "100",
            "--pose-rate",
            pose_rate,
            "--no-distortion",
            "--json",
            "-",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        (out, serde_json::from_slice(&o.stdout).unwrap())
    };
    let (quiet, rep) = sim("sim-noise0.mcap", "0", "30");
    let cams = rep["cameras"].as_object().unwrap();
    assert_eq!(cams.keys().collect::<Vec<_>>(), ["0", "1", "2", "3"]);
    for (n, c) in cams {
        assert_eq!(c["dropout_setting"], 0.5, "{n}");
        assert_eq!(c["false_positive_setting"], 0.02, "{n}");
        let st = |k: &str| c["stats"][k].as_f64().unwrap();
        let dropped = st("dropped") / st("frames_in_view");
        assert!(
            (0.3..0.7).contains(&dropped),
            "camera {n}: {dropped} dropped"
        );
        let fp = st("false_positives") / st("frames");
        assert!(
            (0.01..0.035).contains(&fp),
            "camera {n}: {fp} false positives"
        );
    }
    let meta = info(&quiet);
    assert_eq!(meta["metadata"]["players"], "novice-A");
    assert_eq!(meta["metadata"]["profile"], "novice");
    for n in ["0", "1", "2", "3"] {
        let c = &meta["cameras"][n];
        let hz = c["frame_rate_hz"].as_f64().unwrap();
        assert!((hz - 100.0).abs() < 0.5, "camera {n}: {hz} Hz");
        let cal = c["calibration"].as_str().unwrap();
        assert!(
            cal.contains("([0.0, 0.0, 0.0, 0.0, 0.0])"),
            "camera {n}: {cal}"
        );
    }
    assert!(meta["cameras"].get("4").is_none());
    let pose_frames = |s: &Path| info(s)["pose_frames"].as_u64().unwrap();
    let (noisy, _) = sim("sim-noise3.mcap", "3", "60");
    let medians = |s: &Path| -> Vec<f64> {
        let o = ballrig(&[
            "replay",
            s.to_str().unwrap(),
            "--fast",
            "--quiet",
            "--json",
            "-",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["camera_residuals_px"]
            .as_object()
            .unwrap()
            .values()
            .map(|c| c["median"].as_f64().unwrap())
            .collect()
    };
    // Pose frames around each contact: twice as many at 60 Hz (308 and
    // 616 measured).
    let (p30, p60) = (pose_frames(&quiet), pose_frames(&noisy));
    assert!(
        p30 > 200 && p60.abs_diff(2 * p30) <= p30 / 50,
        "{p30} vs {p60} pose frames"
    );
    let (a, b) = (medians(&quiet), medians(&noisy));
    assert!(a.iter().all(|m| *m <= 1.25), "noise 0: {a:?} px");
    assert!(
        b.iter().all(|m| (2.75..4.25).contains(m)),
        "noise 3: {b:?} px"
    );
}

#[test]
fn the_ball_file_and_the_bounce_set_the_model_and_a_bad_ball_file_is_refused() {
    let second = |v: &serde_json::Value| v["landing_rmse_m"]["second"].clone();
    let built_in = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ball.toml");
    let (c1, default) = replay(&[]);
    let (c2, file) = replay(&["--ball", built_in, "--bounce", "slip"]);
    let (c3, grip) = replay(&["--bounce", "grip"]);
    let slick = tmp("slick.toml");
    let text = std::fs::read_to_string(built_in).unwrap();
    std::fs::write(&slick, text.replacen("value = 0.62", "value = 0.3", 1)).unwrap();
    let (c4, low_mu) = replay(&["--ball", slick.to_str().unwrap()]);
    assert_eq!((c1, c2, c3, c4), (Some(0), Some(0), Some(0), Some(0)));
    // The built-in ball with the slip bounce is the default, exactly, and
    // the results say which ball and bounce ran.
    assert_eq!(second(&default), second(&file));
    assert_eq!(default["ball"], file["ball"]);
    assert_eq!(default["ball"]["bounce"], "slip");
    assert_eq!(default["ball"]["friction"], 0.62);
    assert_eq!(grip["ball"]["bounce"], "grip");
    assert_eq!(grip["ball"]["e_z"], 0.79);
    assert_eq!(low_mu["ball"]["friction"], 0.3);
    assert_ne!(second(&default), second(&grip), "grip is another bounce");
    assert_ne!(
        second(&default),
        second(&low_mu),
        "mu moves the second landing"
    );
    for v in [&default, &grip, &low_mu] {
        assert_eq!(
            v["landing_rmse_m"]["first"]["mean"][0], default["landing_rmse_m"]["first"]["mean"][0],
            "the first landing's first stage is before any bounce"
        );
    }
    // Refused with exit 2, naming the file and the key, for replay and serve.
    for (edit, key) in [
        ("value = 0.62", "value = 0.0"),
        ("value = 0.893", "value = 1.5"),
        ("value = 0.55", "value = nan"),
        ("value = 0.62", "value = 1e300"),
        ("sigma = 0.03", "sigma = 1e300"),
    ]
    .iter()
    .map(|(a, b)| (text.replacen(a, b, 1), *b))
    {
        let bad = tmp("bad-ball.toml");
        std::fs::write(&bad, &edit).unwrap();
        let b = bad.to_str().unwrap();
        let cal = session().to_str().unwrap();
        for args in [
            vec!["replay", cal, "--fast", "--quiet", "--ball", b],
            vec!["serve", "--calibration", cal, "--ball", b],
        ] {
            let o = ballrig(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?} {key}: {err}");
            assert!(err.contains("bad-ball.toml: key `"), "{args:?}: {err}");
        }
    }
    let missing = tmp("missing-ball.toml");
    std::fs::write(&missing, text.split("[friction]").next().unwrap()).unwrap();
    let o = ballrig(&[
        "replay",
        session().to_str().unwrap(),
        "--fast",
        "--ball",
        missing.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("missing-ball.toml") && err.contains("friction"),
        "{err}"
    );
}

/// `fit-ball` on two simulated 20-shot sessions (competitive seed 201,
/// novice seed 201, not the fixtures'): the restitution law from their
/// detections alone near the truth's e = 0.95 - 0.0175 v_n (measured
/// e0 0.9618 +- 0.0056, e1 0.0180 +- 0.0010; bounds: 0.03 and 0.003,
/// about five standard errors); too few slid bounces for mu, refused
/// by name with exit 1 and the prior's value kept; the file replays. On
/// the 3-shot session every key is refused and no file is written.
#[test]
fn fit_ball_fits_the_restitution_from_detections_and_names_what_it_cannot_determine() {
    let mut sessions = Vec::new();
    for (profile, name) in [("competitive", "fit-c.mcap"), ("novice", "fit-n.mcap")] {
        let p = tmp(name);
        let o = ballrig(&[
            "simulate",
            "--shots",
            "20",
            "--seed",
            "201",
            "--profile",
            profile,
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        sessions.push(p.to_str().unwrap().to_owned());
    }
    let out = tmp("fitted.toml");
    let json = tmp("fit.json");
    let o = ballrig(
        &[
            &["fit-ball"],
            &sessions.iter().map(String::as_str).collect::<Vec<_>>()[..],
            &[
                "--out",
                out.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("friction not determined"), "{err}");
    let fit: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let law = &fit["e0_e1"][0];
    let (e0, e1) = (law[0].as_f64().unwrap(), law[1].as_f64().unwrap());
    assert!(
        (e0 - 0.95).abs() < 0.03 && (e1 - 0.0175).abs() < 0.003,
        "e0 {e0} e1 {e1}"
    );
    assert!(
        fit["bounces"].as_array().unwrap().len() >= 40,
        "{}",
        fit["bounces"]
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains(&format!("value = {}", (e0 * 1e5).round() / 1e5)),
        "{text}"
    );
    assert!(
        text.contains("[friction]\nvalue = 0.62\n"),
        "the prior's mu kept: {text}"
    );
    let (code, _) = replay(&["--ball", out.to_str().unwrap()]);
    assert_eq!(code, Some(0));

    let few = tmp("few.toml");
    let o = ballrig(&[
        "fit-ball",
        session().to_str().unwrap(),
        "--out",
        few.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    for key in [
        "restitution_e0",
        "restitution_e1",
        "friction",
        "drag_coefficient",
    ] {
        assert!(
            err.contains(&format!("{key} not determined")),
            "{key}: {err}"
        );
    }
    // Nothing determined: no ball file that would only repeat the prior.
    assert!(err.contains("nothing determined"), "{err}");
    assert!(!few.exists(), "{} written", few.display());
}

/// A ball carried in a session's metadata (`import csv --ball`) is the
/// replay's without `--ball`, and `--ball` overrides it; `import` refuses a
/// bad ball file naming it and the key.
#[test]
fn a_ball_carried_in_the_session_is_used_and_given_way_to() {
    let built_in = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ball.toml");
    let text = std::fs::read_to_string(built_in).unwrap();
    let court = tmp("court.toml");
    std::fs::write(&court, text.replacen("value = 0.62", "value = 0.45", 1)).unwrap();
    let bad = tmp("court-bad.toml");
    std::fs::write(&bad, text.replacen("value = 0.62", "value = -1.0", 1)).unwrap();
    let (csv, cal) = generic_inputs("carried");
    let out = tmp("carried.mcap");
    let import = |ball: &Path| {
        ballrig(&[
            "import",
            "csv",
            csv.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--format",
            "generic",
            "--ball",
            ball.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = import(&bad);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("court-bad.toml: key `friction`"), "{err}");
    let o = import(&court);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(info(&out)["metadata"]["ball"]
        .as_str()
        .unwrap()
        .contains("value = 0.45"));
    let results = |args: &[&str]| {
        let o = ballrig(
            &[
                &[
                    "replay",
                    out.to_str().unwrap(),
                    "--fast",
                    "--quiet",
                    "--json",
                    "-",
                ],
                args,
            ]
            .concat(),
        );
        serde_json::from_slice::<serde_json::Value>(&o.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)))
    };
    assert_eq!(results(&[])["ball"]["friction"], 0.45, "the session's ball");
    assert_eq!(
        results(&["--ball", built_in])["ball"]["friction"],
        0.62,
        "--ball first"
    );
}

/// The learnable bounce factor (`--court learned`, the default): started
/// from a ball whose restitution at 8 m/s is 0.72 (e0 0.80 +- 0.08) where
/// the simulator's is 0.81, the default fixture's flights take the
/// learned restitution most of the way there and narrow its prior, and the
/// second landing at stage 2 is far better than with the court held at
/// the file's values (measured: e(8 m/s) 0.833 after 20 flights, e0's
/// sigma 0.045; stage 2 0.310 against 1.210 m); `--court fixed` reports no
/// learned court.
#[test]
fn a_learned_court_moves_toward_the_sessions_restitution() {
    let built_in = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ball.toml");
    let text = std::fs::read_to_string(built_in).unwrap();
    let off = tmp("dead-court.toml");
    let dead = text.replacen(
        "[restitution_e0]\nvalue = 0.893\nsigma = 0.04",
        "[restitution_e0]\nvalue = 0.80\nsigma = 0.08",
        1,
    );
    assert_ne!(
        dead, text,
        "the built-in ball's e0 is where the test expects"
    );
    std::fs::write(&off, dead).unwrap();
    let session = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/default.mcap");
    let results = |court: &[&str]| {
        let o = ballrig(
            &[
                &[
                    "replay",
                    session,
                    "--fast",
                    "--quiet",
                    "--spin-prior",
                    "label",
                    "--ball",
                    off.to_str().unwrap(),
                    "--json",
                    "-",
                ],
                court,
            ]
            .concat(),
        );
        serde_json::from_slice::<serde_json::Value>(&o.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)))
    };
    let learned = results(&[]);
    let fixed = results(&["--court", "fixed"]);
    let c = &learned["ball"]["learned"];
    let (e0, e1) = (
        c["restitution_e0"]["value"].as_f64().unwrap(),
        c["restitution_e1"]["value"].as_f64().unwrap(),
    );
    // The simulator's law, 0.95 - 0.0175 v_n, at 8 m/s.
    let truth = 0.95 - 0.0175 * 8.0;
    let (start, now) = (0.80 - 0.01 * 8.0, e0 - 8.0 * e1);
    assert!(
        (now - truth).abs() < 0.4 * (start - truth).abs(),
        "e(8 m/s) learned {now:.3}, from {start:.3}, truth {truth:.3}"
    );
    assert!(c["flights"].as_u64().unwrap() >= 15, "{c}");
    assert!(c["restitution_e0"]["sigma"].as_f64().unwrap() < 0.08, "{c}");
    assert!(fixed["ball"].get("learned").is_none(), "{}", fixed["ball"]);
    let stage2 = |r: &serde_json::Value| r["landing_rmse_m"]["second"]["mean"][1].as_f64().unwrap();
    assert!(
        stage2(&learned) < 0.5 * stage2(&fixed),
        "second landing at stage 2: learned {} fixed {}",
        stage2(&learned),
        stage2(&fixed)
    );
}

/// `simulate --world mismatch` draws the ball's and court's constants away
/// from the estimator's built-in ball, says which in the session's
/// metadata, and is as deterministic as the built-in world (same seeds,
/// same bytes); the built-in world writes no such key. `--profile
/// launcher` shoots with under 3 Hz of spin.
#[test]
fn simulate_world_mismatch_and_the_launcher_profile_do_what_they_say() {
    let made = |name: &str, world_seed: &str| {
        let p = tmp(name);
        let o = ballrig(&[
            "simulate",
            "--shots",
            "3",
            "--seed",
            "5",
            "--world",
            "mismatch",
            "--world-seed",
            world_seed,
            "--profile",
            "launcher",
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        p
    };
    let (a, b, c) = (
        made("world-a.mcap", "9"),
        made("world-b.mcap", "9"),
        made("world-c.mcap", "10"),
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let world = info(&a)["metadata"]["world"].as_str().unwrap().to_string();
    assert!(world.starts_with("mismatch: C_D "), "{world}");
    assert_ne!(
        info(&c)["metadata"]["world"].as_str().unwrap(),
        world,
        "another world seed, another world"
    );
    assert!(info(session())["metadata"].get("world").is_none());
    let truth = rig::truth::SessionTruth::read(&a).unwrap();
    assert_eq!(truth.shots.len(), 3);
    for s in truth.shots.values() {
        let hz = s.spin.unwrap().norm() / std::f64::consts::TAU;
        assert!(hz <= 3.0 + 1e-9, "shot {}: {hz:.2} Hz", s.id);
    }
}
