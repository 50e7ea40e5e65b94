//! The rooms of both scene sets sound furnished: their reverberation,
//! measured (T30, Schroeder) from responses synthesised in every room, lies
//! in the ranges furnished dwellings measure (issue: furnished acoustics).
//! The target ranges and their sources are in `mastavn_sim::generate`.

use mastavn_acoustics::scene::SceneAcoustics;
use mastavn_acoustics::survey::{self, RoomReport, Spread};
use mastavn_sim::scene::RoomKind;
use mastavn_sim::SceneSet;

fn measured(set: SceneSet) -> Vec<RoomReport> {
    (0..set.len())
        .flat_map(|i| {
            let scene = set.generate(i);
            survey::rooms(&scene, &SceneAcoustics::new(&scene), 16_000, true)
        })
        .collect()
}

fn mid_t30(rooms: &[RoomReport], keep: impl Fn(RoomKind) -> bool) -> Spread {
    Spread::of(rooms.iter().filter(|r| keep(r.kind)).map(|r| r.mid_t30_s.expect("measured"))).expect("rooms")
}

fn check(set: SceneSet) {
    let rooms = measured(set);
    // The measurement agrees with the model it was synthesised from.
    let errors: Vec<f32> = rooms.iter().map(|r| (r.mid_t30_s.unwrap() / r.mid_rt60_s - 1.0).abs()).collect();
    let typical = Spread::of(errors.iter().copied()).unwrap().median;
    let worst = errors.iter().fold(0.0f32, |m, &e| m.max(e));
    assert!(
        typical < 0.05 && worst < 0.25,
        "{set}: T30 against Eyring, median error {typical}, worst {worst}"
    );

    let all = mid_t30(&rooms, |_| true);
    assert!((0.3..=0.8).contains(&all.median), "{set}: median mid-band T30 {all:?}");
    let living = mid_t30(&rooms, |k| matches!(k, RoomKind::Living | RoomKind::Bedroom | RoomKind::HotelRoom));
    assert!(
        (0.3..=0.7).contains(&living.median) && living.p90 < 0.9,
        "{set}: living rooms and bedrooms {living:?}"
    );
    let wet = mid_t30(&rooms, |k| matches!(k, RoomKind::Kitchen | RoomKind::Bathroom));
    assert!(wet.median > living.median && wet.median < 1.5, "{set}: kitchens and bathrooms {wet:?}");
    if rooms.iter().any(|r| r.kind == RoomKind::Corridor) {
        let halls = mid_t30(&rooms, |k| k == RoomKind::Corridor);
        assert!(halls.median < 1.0, "{set}: corridors {halls:?}");
    }
    let offices = mid_t30(&rooms, |k| matches!(k, RoomKind::Office | RoomKind::Meeting));
    assert!(
        (0.4..=0.8).contains(&offices.median) && offices.p10 > 0.25 && offices.p90 < 1.0,
        "{set}: offices and meeting rooms {offices:?}"
    );
    // Nine rooms in ten ring for well under the 2–3 s of bare rooms (the
    // longest are large tiled kitchens and bathrooms).
    assert!(all.p90 < 1.6, "{set}: {all:?}");
}

#[test]
fn replica_like_rooms_reverberate_like_furnished_rooms() {
    check(SceneSet::ReplicaLike);
}

#[test]
fn mp3d_like_rooms_reverberate_like_furnished_rooms() {
    check(SceneSet::Mp3dLike);
}
