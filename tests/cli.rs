//! End-to-end tests of the `mastavn` command line, run as a user would run
//! it: the real binary, real files, exit codes and messages.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{tiny, TempDir};

/// A scratch directory of this crate's.
fn temp_dir(tag: &str) -> TempDir {
    TempDir::new("cli", tag)
}

fn mastavn(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mastavn")).args(args).output().expect("mastavn runs")
}

fn ok(args: &[&str]) -> String {
    let out = mastavn(args);
    assert!(out.status.success(), "mastavn {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs a command that must fail and returns its stderr.
fn fails(args: &[&str]) -> String {
    let out = mastavn(args);
    assert!(!out.status.success(), "mastavn {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

fn is_png(path: &str) -> bool {
    std::fs::read(Path::new(path)).map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n")).unwrap_or(false)
}

#[test]
fn oracle_eval_is_perfect_on_every_set_and_split() {
    for set in ["replica-like", "mp3d-like"] {
        for split in ["train", "val", "test"] {
            for agents in ["1", "2"] {
                let out = ok(&[
                    "eval",
                    "--policy",
                    "oracle",
                    "--set",
                    set,
                    "--split",
                    split,
                    "--sounds",
                    "heard",
                    "--agents",
                    agents,
                    "--episodes",
                    "30",
                    "--seed",
                    "0",
                    "--json",
                ]);
                let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
                for key in ["sr", "spl", "sna", "teacher_agreement"] {
                    assert_eq!(v[key].as_f64(), Some(100.0), "{set} {split} {agents}: {out}");
                }
                assert_eq!(v["episodes"].as_u64(), Some(30));
            }
        }
    }
}

#[test]
fn random_eval_scores_far_below_and_prints_a_table() {
    let out = ok(&["eval", "--policy", "random-walk", "--set", "replica-like", "--episodes", "50", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["spl"].as_f64().unwrap() < 30.0, "{out}");
    let table = ok(&["eval", "--policy", "random", "--episodes", "20"]);
    assert!(table.contains("SR (%)") && table.contains("SPL (%)") && table.contains("SNA (%)"), "{table}");
}

#[test]
fn episodes_are_byte_identical_for_a_seed() {
    let dir = temp_dir("episodes");
    let (a, b, c) = (dir.file("a.json"), dir.file("b.json"), dir.file("c.json"));
    let args = |out: &str, seed: &str| {
        ok(&[
            "episodes",
            "--set",
            "mp3d-like",
            "--split",
            "test",
            "--sounds",
            "unheard",
            "--count",
            "20",
            "--seed",
            seed,
            "--out",
            out,
        ])
    };
    args(&a, "4");
    args(&b, "4");
    args(&c, "5");
    let (ja, jb, jc) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), std::fs::read(&c).unwrap());
    assert_eq!(ja, jb);
    assert_ne!(ja, jc);
    let v: serde_json::Value = serde_json::from_slice(&ja).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 20);
    // The file can be evaluated and drawn.
    let eval = ok(&["eval", "--policy", "oracle", "--episode-file", &a, "--json"]);
    assert!(eval.contains("\"sr\":100.0"), "{eval}");
    let scene = v["episodes"][0]["scene"].as_str().unwrap().to_string();
    let map = dir.file("map.png");
    ok(&[
        "scenes",
        "draw",
        "--set",
        "mp3d-like",
        "--scene",
        &scene,
        "--out",
        &map,
        "--episodes",
        &a,
        "--episode",
        "0",
    ]);
    assert!(is_png(&map));
}

#[test]
fn scenes_list_and_draw() {
    let out = ok(&["scenes", "list", "--set", "replica-like", "--split", "val", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 4);
    let table = ok(&["scenes", "list", "--set", "mp3d-like"]);
    assert!(table.contains("house_84") && table.contains("85 scenes"));
    let dir = temp_dir("draw");
    let map = dir.file("map.png");
    ok(&["scenes", "draw", "--set", "replica-like", "--scene", "apartment_0", "--out", &map]);
    assert!(is_png(&map));
}

#[test]
fn render_writes_depth_and_rgb_deterministically() {
    let dir = temp_dir("render");
    let (d1, d2, rgb) = (dir.file("d1.png"), dir.file("d2.png"), dir.file("rgb.png"));
    let base = ["render", "--set", "replica-like", "--scene", "office_0", "--node", "10", "--heading", "90"];
    ok(&[&base[..], &["--out", &d1, "--rgb", &rgb]].concat());
    ok(&[&base[..], &["--out", &d2]].concat());
    assert!(is_png(&d1) && is_png(&rgb));
    assert_eq!(std::fs::read(&d1).unwrap(), std::fs::read(&d2).unwrap());
}

#[test]
fn bad_input_is_named_and_exits_non_zero() {
    let dir = temp_dir("bad");
    let out = dir.file("x.png");
    let render = |scene: &str, node: &str, heading: &str, out: &str| {
        fails(&[
            "render",
            "--set",
            "replica-like",
            "--scene",
            scene,
            "--node",
            node,
            "--heading",
            heading,
            "--out",
            out,
        ])
    };
    assert!(render("kitchen_9", "0", "0", &out).contains("no scene `kitchen_9`"));
    assert!(render("room_0", "100000", "0", &out).contains("node 100000 is out of range"));
    assert!(render("room_0", "-3", "0", &out).contains("node -3 is out of range"));
    assert!(render("room_0", "0", "45", &out).contains("heading 45° is not a multiple of 90"));
    let unwritable = "/proc/mastavn-cannot-write-here/x.png";
    assert!(
        render("room_0", "0", "0", unwritable).contains("cannot write /proc/mastavn-cannot-write-here/x.png")
    );
    for n in ["0", "9"] {
        let err = fails(&["eval", "--policy", "oracle", "--agents", n]);
        assert!(err.contains(&format!("number of agents {n} is outside 1..=8")), "{err}");
    }
    let err = fails(&[
        "episodes",
        "--set",
        "replica-like",
        "--split",
        "train",
        "--sounds",
        "unheard",
        "--count",
        "3",
        "--out",
        &dir.file("e.json"),
    ]);
    assert!(err.contains("`unheard` sounds are held out"), "{err}");
    let err = fails(&[
        "episodes",
        "--set",
        "replica-like",
        "--split",
        "test",
        "--count",
        "3",
        "--out",
        "/proc/nope/e.json",
    ]);
    assert!(err.contains("cannot write /proc/nope/e.json"), "{err}");
    let err = fails(&["scenes", "list", "--set", "replica"]);
    assert!(err.contains("invalid value 'replica'"), "{err}");
    assert!(!Path::new(&out).exists(), "nothing written on failure");
}

#[test]
fn rir_spectrogram_and_sounds_commands() {
    let dir = temp_dir("audio");
    let (rir, rir2, shoe, snd, spec, spec2) = (
        dir.file("rir.wav"),
        dir.file("rir2.wav"),
        dir.file("shoe.wav"),
        dir.file("s.wav"),
        dir.file("s.npy"),
        dir.file("t.npy"),
    );
    let scene_rir = |out: &str| {
        ok(&[
            "rir",
            "--set",
            "mp3d-like",
            "--scene",
            "house_03",
            "--source",
            "10",
            "--receiver",
            "50",
            "--heading",
            "90",
            "--out",
            out,
        ])
    };
    scene_rir(&rir);
    scene_rir(&rir2);
    assert_eq!(std::fs::read(&rir).unwrap(), std::fs::read(&rir2).unwrap(), "deterministic RIR");
    ok(&[
        "rir",
        "--shoebox",
        "5,4,3",
        "--absorption",
        "0.3",
        "--source",
        "1,1,1.5",
        "--receiver",
        "3,2.5,1.5",
        "--omni",
        "--sample-rate",
        "16000",
        "--out",
        &shoe,
    ]);
    let wav = std::fs::read(&shoe).unwrap();
    assert!(wav.starts_with(b"RIFF") && wav.len() > 8000 * 4, "a one-channel float WAV of 0.5 s");
    ok(&["sounds", "export", "--id", "84", "--out", &snd]);
    let out = ok(&["spectrogram", &snd, "--rir", &rir, "--out", &spec]);
    assert!(out.contains("shape [65,"), "{out}");
    let npy = std::fs::read(&spec).unwrap();
    assert!(npy.starts_with(b"\x93NUMPY"));
    let header = String::from_utf8_lossy(&npy[10..128]);
    assert!(header.contains("'shape': (65,") && header.contains(", 2)"), "{header}");
    ok(&["spectrogram", &snd, "--out", &spec2]);
    let list = ok(&["sounds", "list", "--split", "test", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&list).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 18);
}

#[test]
fn bad_audio_input_is_named() {
    let dir = temp_dir("badaudio");
    let text = dir.file("notes.wav");
    std::fs::write(&text, "this is not audio").unwrap();
    let err = fails(&["spectrogram", &text, "--out", &dir.file("x.npy")]);
    assert!(err.contains("notes.wav") && err.contains("not a readable WAV"), "{err}");
    let missing = dir.file("missing.wav");
    let err = fails(&["spectrogram", &missing, "--out", &dir.file("x.npy")]);
    assert!(err.contains("missing.wav"), "{err}");
    let shoe = |alpha: &str, src: &str| {
        fails(&[
            "rir",
            "--shoebox",
            "5,4,3",
            "--absorption",
            alpha,
            "--source",
            src,
            "--receiver",
            "2,2,1.5",
            "--out",
            &dir.file("r.wav"),
        ])
    };
    assert!(shoe("1.5", "1,1,1").contains("absorption 1.5 must be strictly between 0 and 1"));
    assert!(shoe("0", "1,1,1").contains("absorption 0 must be strictly between 0 and 1"));
    assert!(shoe("0.3", "9,1,1").contains("source [9.0, 1.0, 1.0] is outside the [5.0, 4.0, 3.0] m room"));
    assert!(shoe("0.3", "1,1").contains("expected three comma-separated numbers"));
    let err = fails(&["sounds", "export", "--id", "102", "--out", &dir.file("s.wav")]);
    assert!(err.contains("sound id 102 is out of range"), "{err}");
    let err = fails(&[
        "rir",
        "--set",
        "replica-like",
        "--scene",
        "room_0",
        "--source",
        "0",
        "--receiver",
        "99999",
        "--out",
        &dir.file("r.wav"),
    ]);
    assert!(err.contains("node 99999 is out of range"), "{err}");
}

/// The shared tiny config for 64 env steps (4 updates) with a final evaluation of 2
/// episodes and a validation every 2 updates.
fn tiny_train() -> String {
    tiny("").replace("total_env_steps = 96", "total_env_steps = 64").replace("episodes = 0", "episodes = 2")
        + "\n[validate]\nevery = 2\nepisodes = 2\n"
}

/// The real training entry point for a few updates (cleanrl-style smoke test).
#[test]
fn train_inline_runs_end_to_end_on_a_tiny_config() {
    let dir = temp_dir("train");
    let cfg = dir.file("tiny.toml");
    std::fs::write(&cfg, tiny_train()).unwrap();
    let out_dir = dir.file("run");
    let out = ok(&["train", "--inline", "--config", &cfg, "--out", &out_dir, "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["env_steps"].as_u64(), Some(64));
    assert_eq!(v["eval"]["episodes"].as_u64(), Some(2));
    let metrics = std::fs::read_to_string(format!("{out_dir}/metrics.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = metrics.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4, "64 env steps / (8 steps × 2 envs) = 4 updates");
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["update"].as_u64(), Some(i as u64 + 1));
        // Validated after updates 2 and 4, on 2 val episodes each way.
        assert_eq!(l["val"]["episodes"].as_u64(), (i % 2 == 1).then_some(2), "line {i}: {l}");
        assert!(l["ppo"]["entropy"].as_f64().unwrap() > 0.0);
        assert!(l["ppo"]["optimizer_steps"].as_u64().unwrap() >= 1);
    }
    assert!(Path::new(&format!("{out_dir}/best.safetensors")).exists(), "the best validated policy is kept");
    // The checkpoint evaluates like any policy, deterministically.
    let ckpt = format!("{out_dir}/checkpoint.safetensors");
    let args = [
        "eval",
        "--policy",
        &ckpt,
        "--set",
        "mp3d-like",
        "--split",
        "val",
        "--sounds",
        "unheard",
        "--episodes",
        "2",
        "--json",
    ];
    let a = ok(&args);
    let b = ok(&args);
    assert_eq!(a, b);
    let v: serde_json::Value = serde_json::from_str(a.trim()).unwrap();
    assert_eq!(v["episodes"].as_u64(), Some(2));
    // Sampled actions are seeded: the same seed, the same result.
    let mut sampled = args.to_vec();
    sampled.extend(["--sample", "--seed", "4"]);
    assert_eq!(ok(&sampled), ok(&sampled));
    // Figures: the learning curve written by the run, the same from the
    // metrics file, and a trajectory map of a training episode.
    assert!(is_png(&format!("{out_dir}/curve.png")));
    let curve = dir.file("curve.png");
    let msg = ok(&["figure", "curve", "--metrics", &format!("{out_dir}/metrics.jsonl"), "--out", &curve]);
    assert!(msg.contains("4 updates") && is_png(&curve), "{msg}");
    let map = dir.file("traj.png");
    let msg =
        ok(&["figure", "trajectories", "--policy", &ckpt, "--training", "--episode", "1", "--out", &map]);
    assert!(msg.contains("training episodes") && is_png(&map), "{msg}");
    let att = dir.file("att.png");
    let msg = ok(&["figure", "attention", "--policy", &ckpt, "--training", "--step", "2", "--out", &att]);
    assert!(msg.contains("at step 2") && is_png(&att), "{msg}");
    let err =
        fails(&["figure", "attention", "--policy", &ckpt, "--training", "--step", "100000", "--out", &att]);
    assert!(err.contains("the episode ended after"), "{err}");
    let err = fails(&["eval", "--policy", &ckpt, "--set", "replica-like", "--episodes", "1"]);
    assert!(err.contains("was trained for 2 agents on mp3d-like"), "{err}");
    let err = fails(&["eval", "--policy", "nonsense.safetensors", "--episodes", "1"]);
    assert!(err.contains("no such checkpoint file"), "{err}");
    // `--resume` with a checkpoint of another model (this run's, under the default
    // config) or with a file that is no checkpoint: refused before anything starts, the
    // run's files as they were.
    let config_before = std::fs::read(format!("{out_dir}/config.toml")).unwrap();
    let err = fails(&["train", "--resume", "--out", &out_dir]);
    assert!(
        err.contains("--resume: cannot continue") && err.contains("in the file but the model expects"),
        "{err}"
    );
    assert_eq!(std::fs::read(format!("{out_dir}/config.toml")).unwrap(), config_before);
    assert!(!Path::new(&format!("{out_dir}/actor-0.json")).exists(), "no actor started");
    // `--init`: the tiny run's weights start another tiny run; a run of another
    // model (the default config's) refuses them before anything is written.
    let again = dir.file("again");
    let out = ok(&["train", "--inline", "--config", &cfg, "--init", &ckpt, "--out", &again, "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["init"].as_str(), Some(ckpt.as_str()));
    assert_eq!(v["env_steps"].as_u64(), Some(64), "fresh counters: the whole budget again");
    let other = dir.file("other");
    for inline in [true, false] {
        let mut args = vec!["train", "--init", &ckpt, "--out", &other];
        if inline {
            args.push("--inline");
        }
        let err = fails(&args);
        assert!(err.contains("--init: cannot start from it") && err.contains("does not fit"), "{err}");
        assert!(!Path::new(&other).exists(), "nothing written");
    }
    let err =
        fails(&["train", "--inline", "--config", &cfg, "--init", "missing.safetensors", "--out", &other]);
    assert!(err.contains("--init: no checkpoint at missing.safetensors"), "{err}");
    let broken = dir.file("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(format!("{broken}/checkpoint.safetensors"), b"garbage\n").unwrap();
    let err = fails(&["train", "--resume", "--config", &cfg, "--out", &broken]);
    assert!(err.contains("not a valid safetensors checkpoint"), "{err}");
    assert_eq!(std::fs::read(format!("{broken}/checkpoint.safetensors")).unwrap(), b"garbage\n");
    assert!(!Path::new(&format!("{broken}/config.toml")).exists(), "nothing written");
}

#[test]
fn bad_training_configs_name_the_key_and_start_nothing() {
    let dir = temp_dir("badcfg");
    let cases = [
        ("[env]\nagentz = 2\n", "agentz"),
        ("[ppo]\nlr = -0.001\n", "lr"),
        ("[env]\nagents = 0\n", "env.agents"),
        ("[env]\nenvs = 0\n", "env.envs"),
        ("[env]\nthreads = 1000\n", "env.threads"),
        ("total_env_steps = \"many\"\n", "total_env_steps"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let cfg = dir.file(&format!("bad{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out_dir = dir.file(&format!("run{i}"));
        let err = fails(&["train", "--inline", "--config", &cfg, "--out", &out_dir]);
        assert!(err.contains(key), "{text:?}: {err}");
        assert!(!Path::new(&out_dir).exists(), "nothing started for {text:?}");
    }
    let err = fails(&["train", "--config", "no-such-preset-or-file"]);
    assert!(err.contains("cannot read config no-such-preset-or-file"), "{err}");
}

/// `bench sim` hands each case to the library that measures it (`mastavn_acoustics::bench`,
/// `mastavn_run::bench`, whose tests check the numbers) and prints one JSON object per case
/// and policy.
#[test]
fn bench_sim_prints_one_report_per_case_and_policy() {
    let out = ok(&["bench", "sim", "--set", "mp3d-like", "--case", "miss", "--seconds", "0.05", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((&v["bench"], &v["case"], &v["set"]), (&"sim".into(), &"miss".into(), &"mp3d-like".into()));
    assert!(v["observations_per_path"].as_u64().unwrap() > 0, "{out}");
    let dir = temp_dir("stream");
    let cfg = dir.file("tiny.toml");
    std::fs::write(&cfg, tiny("")).unwrap();
    let out = ok(&["bench", "sim", "--case", "stream", "--config", &cfg, "--seconds", "0.3", "--json"]);
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "{out}");
    for (v, policy) in lines.iter().zip(["random-walk", "oracle"]) {
        assert_eq!(
            (&v["case"], &v["policy"], &v["set"]),
            (&"stream".into(), &policy.into(), &"mp3d-like".into())
        );
        // The tiny config's 2 environments × 2 agents, from the config the flag named.
        let steps = v["agent_steps"].as_u64().unwrap();
        assert!(steps > 0 && steps % 4 == 0, "{v}");
    }
}

#[test]
fn scenes_acoustics_reports_every_room_and_the_spread() {
    let out = ok(&["scenes", "acoustics", "--set", "replica-like", "--scene", "apartment_0", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rooms = v["rooms"].as_array().unwrap();
    assert!(rooms.len() >= 4 && rooms.iter().all(|r| r["scene"] == "apartment_0"));
    for r in rooms {
        let (eyring, t30) = (r["mid_rt60_s"].as_f64().unwrap(), r["mid_t30_s"].as_f64().unwrap());
        assert!((t30 / eyring - 1.0).abs() < 0.25, "{r}");
        assert_eq!(r["rt60_s"].as_array().unwrap().len(), 6);
        assert!(r["critical_distance_m"].as_f64().unwrap() > 0.1);
    }
    assert_eq!(v["summary"]["rooms"].as_u64().unwrap() as usize, rooms.len());
    let table = ok(&["scenes", "acoustics", "--set", "mp3d-like", "--split", "val", "--no-measure"]);
    assert!(
        table.contains("house_59") && table.contains("in 11 scenes") && table.contains("Eyring"),
        "{table}"
    );
    assert!(
        fails(&["scenes", "acoustics", "--set", "replica-like", "--scene", "nowhere"]).contains("nowhere")
    );
}

#[test]
fn scenes_cue_measures_the_level_difference() {
    let args = ["scenes", "cue", "--set", "mp3d-like", "--split", "val", "--samples", "200", "--json"];
    let out = ok(&args);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["samples"], 200);
    let acc = v["sign_accuracy"].as_f64().unwrap();
    assert!(acc > 60.0, "the level difference tells left from right better than a coin: {v}");
    assert_eq!(ok(&args), out, "the same draw for the same seed");
    assert!(fails(&["scenes", "cue", "--set", "mp3d-like", "--samples", "2"]).contains("--samples 2"));
}

#[test]
fn scenes_probe_reads_the_teacher_action_from_one_observation() {
    let args =
        ["scenes", "probe", "--set", "mp3d-like", "--samples", "600", "--val-samples", "300", "--json"];
    let out = ok(&args);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (both, majority) = (v["both"]["accuracy"].as_f64().unwrap(), v["majority"].as_f64().unwrap());
    // Depth alone tells walls ahead from open floor: well above always
    // answering the most common action.
    assert!(both > majority + 5.0 && v["depth"]["accuracy"].as_f64().unwrap() > majority, "{v}");
    let shares: f64 = v["val_actions"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).sum();
    assert!((shares - 100.0).abs() < 1e-6, "{v}");
    assert_eq!(ok(&args), out, "the same draw for the same seed");
    assert!(fails(&["scenes", "probe", "--set", "mp3d-like", "--samples", "3"]).contains("at least 10"));
}

/// A reader that stops early (`| head`) ends the command quietly, with no
/// panic about a broken pipe.
#[test]
fn a_closed_output_pipe_ends_the_command_quietly() {
    use std::io::Read;
    let mut child = Command::new(env!("CARGO_BIN_EXE_mastavn"))
        .args(["scenes", "acoustics", "--set", "mp3d-like", "--no-measure"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 64];
    child.stdout.as_mut().unwrap().read_exact(&mut first).unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked") && !stderr.contains("Broken pipe"), "{stderr}");
    assert_ne!(out.status.code(), Some(101), "no panic exit");
}
