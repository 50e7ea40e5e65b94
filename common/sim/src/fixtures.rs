//! Hand-made scenes for tests.

use crate::material::Material;
use crate::scene::{Axis, Opening, Rect, Room, RoomKind, Scene};

fn room(rect: Rect) -> Room {
    Room {
        kind: RoomKind::Living,
        rect,
        height: 2.5,
        wall: Material::Plaster,
        floor: Material::WoodFloor,
        ceiling: Material::Plaster,
    }
}

/// One empty 6×4-cell room on a 0.5 m grid (3 m × 2 m, 2.5 m high).
pub fn box_room() -> Scene {
    Scene::build(
        "box".into(),
        0.5,
        6,
        4,
        vec![room(Rect { x0: 0, y0: 0, x1: 6, y1: 4 })],
        Vec::new(),
        Vec::new(),
    )
}

/// Two 4×5 rooms side by side on a 0.5 m grid; the wall between them (line
/// x = 4) has a one-cell door at row 2.
pub fn two_rooms() -> Scene {
    two_rooms_on(0.5, 5, 2)
}

/// Two 4-cell-wide rooms of `rows` rows side by side on a `grid` metre
/// grid; the wall between them (line x = 4) has a one-cell door at row
/// `door_row`.
pub fn two_rooms_on(grid: f32, rows: u32, door_row: u32) -> Scene {
    Scene::build(
        "two".into(),
        grid,
        8,
        rows,
        vec![room(Rect { x0: 0, y0: 0, x1: 4, y1: rows }), room(Rect { x0: 4, y0: 0, x1: 8, y1: rows })],
        Vec::new(),
        vec![Opening { axis: Axis::Vertical, pos: 4, from: door_row, to: door_row + 1 }],
    )
}
