//! Physical checks of the synthesised impulse responses (issue: acoustics).

use mastavn_acoustics::decay::{decay_time, t30};
use mastavn_acoustics::paths::PathKind;
use mastavn_acoustics::rir::{Ears, Rir};
use mastavn_acoustics::scene::SceneAcoustics;
use mastavn_acoustics::synth::{scene_paths, scene_rir, shoebox_rir};
use mastavn_acoustics::{RirConfig, SPEED_OF_SOUND};
use mastavn_sim::nav::{Heading, Pose};
use mastavn_sim::scene::Scene;

fn argmax(x: &[f32]) -> usize {
    (0..x.len()).max_by(|&a, &b| x[a].abs().total_cmp(&x[b].abs())).unwrap()
}

fn energy(x: &[f32]) -> f64 {
    x.iter().map(|&v| v as f64 * v as f64).sum()
}

const WEST_EAR: Ears = Ears::Binaural { left: [-1.0, 0.0, 0.0] }; // facing north

#[test]
fn direct_path_arrives_at_d_over_c_with_one_over_d_amplitude() {
    let mut cfg = RirConfig::for_rate(44_100);
    cfg.max_order = 0;
    cfg.tail = false;
    let room = [20.0, 20.0, 10.0];
    let listener = [10.0, 10.0, 1.5];
    let mut dc = Vec::new();
    for d in [1.3f32, 2.6, 5.2] {
        let src = [10.0 + d, 10.0, 1.5];
        let rir = shoebox_rir(room, 0.5, 0.0, src, listener, Ears::Omni, &cfg);
        let expect = d / SPEED_OF_SOUND * 44_100.0;
        let peak = argmax(rir.channel(0)) as f32;
        assert!((peak - expect).abs() <= 1.0, "d = {d}: peak {peak}, d/c = {expect}");
        dc.push(rir.channel(0).iter().sum::<f32>());
    }
    // Doubling the distance halves the amplitude (air loss at DC is nil).
    assert!((dc[0] / dc[1] - 2.0).abs() < 0.01 && (dc[1] / dc[2] - 2.0).abs() < 0.01, "{dc:?}");
    // With reflections and tail the direct sound is still the peak.
    let full = shoebox_rir(
        [6.0, 5.0, 3.0],
        0.3,
        0.0,
        [1.0, 1.0, 1.5],
        [4.0, 3.5, 1.2],
        Ears::Omni,
        &RirConfig::for_rate(16_000),
    );
    let d = (9.0f32 + 6.25 + 0.09).sqrt();
    assert!((argmax(full.channel(0)) as f32 - d / SPEED_OF_SOUND * 16_000.0).abs() <= 1.0);
}

/// RT60 by Schroeder backward integration, from the −5 to −25 dB slope.
fn schroeder_rt60(h: &[f32], fs: f32) -> f32 {
    decay_time(h, fs, 5.0, 25.0).expect("a decaying response")
}

#[test]
fn shoebox_rt60_matches_eyring_within_twenty_percent() {
    let fs = 16_000;
    let size = [6.0, 4.0, 3.0];
    let (v, s) = (72.0f32, 108.0f32);
    for alpha in [0.1f32, 0.2, 0.35, 0.6] {
        let eyring = 0.161 * v / (-s * (1.0 - alpha).ln());
        let sabine = 0.161 * v / (s * alpha);
        let mut cfg = RirConfig::for_rate(fs);
        cfg.seconds = (eyring * 1.6).max(0.5);
        let rir = shoebox_rir(size, alpha, 0.0, [1.2, 1.1, 1.4], [4.3, 2.7, 1.6], Ears::Omni, &cfg);
        let rt = schroeder_rt60(rir.channel(0), fs as f32);
        assert!(
            (rt / eyring - 1.0).abs() < 0.2,
            "α = {alpha}: measured {rt:.3} s, Eyring {eyring:.3} s, Sabine {sabine:.3} s"
        );
    }
}

/// Furniture's absorption area joins the surfaces': the measured decay
/// follows Eyring with ᾱ = (S α + A_obj) / S.
#[test]
fn a_furnished_shoebox_decays_as_eyring_with_the_added_absorption_area() {
    let fs = 16_000;
    let size = [6.0, 4.0, 3.0];
    let (v, s) = (72.0f32, 108.0f32);
    let alpha = 0.05;
    for objects in [0.0f32, 6.0, 15.0] {
        let a = (s * alpha + objects) / s;
        let eyring = 0.161 * v / (-s * (1.0 - a).ln());
        let mut cfg = RirConfig::for_rate(fs);
        cfg.seconds = eyring * 1.6;
        let rir = shoebox_rir(size, alpha, objects, [1.2, 1.1, 1.4], [4.3, 2.7, 1.6], Ears::Omni, &cfg);
        let rt = t30(rir.channel(0), fs as f32).unwrap();
        assert!(
            (rt / eyring - 1.0).abs() < 0.1,
            "A_obj = {objects} m²: measured {rt:.3} s, Eyring {eyring:.3} s"
        );
    }
}

#[test]
fn interaural_cues_follow_the_source_direction() {
    let fs = 44_100u32;
    let mut cfg = RirConfig::for_rate(fs);
    cfg.max_order = 0;
    cfg.tail = false;
    let room = [20.0, 20.0, 10.0];
    let listener = [10.0, 10.0, 1.5];
    // Facing north, the left ear points west: a source 2 m west is at 90°.
    let left = shoebox_rir(room, 0.5, 0.0, [8.0, 10.0, 1.5], listener, WEST_EAR, &cfg);
    let (l, r) = (left.channel(0), left.channel(1));
    let itd = (argmax(r) as f32 - argmax(l) as f32) / fs as f32;
    let woodworth = 0.0875 / SPEED_OF_SOUND * (std::f32::consts::FRAC_PI_2 + 1.0);
    assert!(itd > 0.0, "left ear first");
    assert!((itd / woodworth - 1.0).abs() < 0.1, "ITD {itd} vs Woodworth {woodworth}");
    assert!(energy(l) > 2.0 * energy(r), "left louder: {} vs {}", energy(l), energy(r));
    // Straight ahead: identical channels.
    let ahead = shoebox_rir(room, 0.5, 0.0, [10.0, 7.0, 1.5], listener, WEST_EAR, &cfg);
    assert_eq!(ahead.channel(0), ahead.channel(1));
}

/// Two 4×4 m rooms on a 1 m grid, joined by a door at y ∈ [3, 4] on x = 4.
fn two_rooms() -> Scene {
    mastavn_sim::fixtures::two_rooms_on(1.0, 4, 3)
}

#[test]
fn around_a_corner_the_sound_comes_from_the_door_and_is_weaker() {
    let scene = two_rooms();
    let sa = SceneAcoustics::new(&scene);
    let cfg = RirConfig::for_rate(44_100);
    let source = scene.cell_node(1, 0).unwrap();
    let node = scene.cell_node(6, 0).unwrap();
    // Facing east, the door (south-west of the listener) is on the right;
    // the source itself is straight behind, through the wall.
    let pose = Pose { node, heading: Heading::from_index(3) };
    let prop = scene_paths(&scene, &sa, source, node, &cfg);
    let strongest = prop.paths.iter().max_by(|a, b| a.gains[3].total_cmp(&b.gains[3])).unwrap();
    assert!(matches!(strongest.kind, PathKind::Diffracted { corners: 1 }), "{:?}", strongest.kind);
    let to_corner = [4.0f32 - 6.5, 3.0 - 0.5];
    let n = (to_corner[0].powi(2) + to_corner[1].powi(2)).sqrt();
    assert!(
        (strongest.dir[0] - to_corner[0] / n).abs() < 0.05
            && (strongest.dir[1] - to_corner[1] / n).abs() < 0.05
    );
    // Diffraction costs level: the corner path is weaker than free space
    // over the same length at every band, more so at high frequencies.
    let length = strongest.delay * SPEED_OF_SOUND;
    assert!(strongest.gains[0] * length < 0.7 && strongest.gains[5] < strongest.gains[0]);

    let rir = scene_rir(&scene, &sa, source, pose, &cfg);
    let (l, r) = (rir.channel(0), rir.channel(1));
    // First significant arrival: the first sample above 10% of the peak.
    let peak = l.iter().chain(r).fold(0.0f32, |m, v| m.max(v.abs()));
    let onset = |x: &[f32]| x.iter().position(|v| v.abs() > 0.1 * peak).unwrap_or(x.len());
    assert!(onset(r) < onset(l), "the right (door-side) ear hears it first: {} vs {}", onset(r), onset(l));
    let early = onset(r)..onset(r) + 441;
    assert!(energy(&r[early.clone()]) > energy(&l[early]), "door side louder");
}

#[test]
fn rirs_are_deterministic() {
    let scene = mastavn_sim::SceneSet::Mp3dLike.generate(3);
    let sa = SceneAcoustics::new(&scene);
    let cfg = RirConfig::for_rate(16_000);
    let pose = Pose { node: 7, heading: Heading::from_index(2) };
    let a: Rir = scene_rir(&scene, &sa, 100, pose, &cfg);
    let b = scene_rir(
        &scene,
        &SceneAcoustics::new(&mastavn_sim::SceneSet::Mp3dLike.generate(3)),
        100,
        pose,
        &cfg,
    );
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.data.iter().all(|v| v.is_finite()) && energy(&a.data) > 0.0);
}
