//! Scenes: the static world agents navigate.
//!
//! Terms used throughout the crate:
//! - **cell**: a square of side `grid` metres (0.5 m replica-like, 1 m
//!   mp3d-like), addressed by column `x` (east) and row `y` (south).
//! - **room**: an axis-aligned rectangle of cells with its own height and
//!   wall/floor/ceiling materials. Cells outside every room are outside the
//!   building.
//! - **wall**: a zero-thickness, full-height surface on a cell boundary between
//!   two different rooms (or a room and the outside), except where an
//!   **opening** (door) interrupts it.
//! - **furniture**: boxes standing on whole cells, with a height; cells under
//!   furniture are not walkable.
//! - **grid node**: a walkable cell that belongs to the scene's single
//!   connected navigation component. Nodes are numbered in row-major cell
//!   order; the navigation graph links 4-neighbouring nodes that no wall
//!   separates (as SoundSpaces' grid graphs do).

use serde::{Deserialize, Serialize};

use crate::heading::Heading;
use crate::material::Material;

/// Marks a cell that belongs to no room (outside the building).
pub const NO_ROOM: u16 = u16::MAX;
/// Marks a missing grid node (not walkable, or a blocked neighbour).
pub const NO_NODE: u32 = u32::MAX;

/// A half-open rectangle of cells `x0..x1` × `y0..y1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rect {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Rect {
    /// Width in cells.
    pub fn w(&self) -> u32 {
        self.x1 - self.x0
    }
    /// Height in cells.
    pub fn h(&self) -> u32 {
        self.y1 - self.y0
    }
    /// Number of cells.
    pub fn area(&self) -> u32 {
        self.w() * self.h()
    }
    /// Whether cell `(x, y)` lies inside.
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }
    /// Whether the two rectangles share a cell.
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
}

/// What a room is used for (drives its furniture and materials).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoomKind {
    /// Living room.
    Living,
    /// Kitchen.
    Kitchen,
    /// Bedroom.
    Bedroom,
    /// Bathroom.
    Bathroom,
    /// Office with desks.
    Office,
    /// Meeting room.
    Meeting,
    /// Corridor or hallway.
    Corridor,
    /// Hotel room.
    HotelRoom,
    /// Storage room.
    Storage,
}

/// A room.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Use of the room.
    pub kind: RoomKind,
    /// Cells it covers.
    pub rect: Rect,
    /// Floor-to-ceiling height in metres.
    pub height: f32,
    /// Material of its walls.
    pub wall: Material,
    /// Material of its floor.
    pub floor: Material,
    /// Material of its ceiling.
    pub ceiling: Material,
}

/// What a furniture box is: it decides how much sound the box absorbs
/// (the box itself is what agents see and walk around).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FurnitureKind {
    /// A bed with mattress and bedding.
    Bed,
    /// An upholstered sofa.
    Sofa,
    /// A wooden table.
    Table,
    /// A tall wooden cabinet or wardrobe.
    Cabinet,
    /// A wooden desk.
    Desk,
    /// Shelves with books.
    Shelf,
    /// A potted plant.
    Plant,
    /// A kitchen counter with a stone top.
    Counter,
    /// A ceramic wash basin.
    Sink,
}

/// A furniture box.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Furniture {
    /// What it is.
    pub kind: FurnitureKind,
    /// Cells it stands on.
    pub rect: Rect,
    /// Height of its top in metres.
    pub height: f32,
    /// Display colour.
    pub colour: [u8; 3],
}

/// The soft furnishings of a room beyond its furniture boxes: rugs on the
/// floor, curtains at the windows, loose textiles. They only absorb sound;
/// none of them blocks sight or paths.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Furnishings {
    /// Floor covered by rugs and mats, m².
    pub rug_m2: f32,
    /// Curtain fabric hung at the windows, m².
    pub curtain_m2: f32,
    /// Loose textiles (cushions, throws, towels, clothes), m² of cloth.
    pub textile_m2: f32,
}

/// Orientation of a cell boundary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Axis {
    /// A boundary line `x = pos` (between columns `pos-1` and `pos`).
    Vertical,
    /// A boundary line `y = pos` (between rows `pos-1` and `pos`).
    Horizontal,
}

/// A door: a gap in the wall on a boundary line, spanning cells `from..to`
/// along it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Opening {
    /// Orientation of the boundary line.
    pub axis: Axis,
    /// Position of the line in cell units.
    pub pos: u32,
    /// First cell along the line.
    pub from: u32,
    /// One past the last cell along the line.
    pub to: u32,
}

/// A finished scene: geometry plus its navigation graph.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Scene name, unique within its set.
    pub name: String,
    /// Cell side in metres.
    pub grid: f32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Rooms; a cell's room index points in here.
    pub rooms: Vec<Room>,
    /// Furniture boxes.
    pub furniture: Vec<Furniture>,
    /// Doors.
    pub openings: Vec<Opening>,
    /// Soft furnishings of each room, indexed like [`Scene::rooms`].
    pub furnishings: Vec<Furnishings>,
    room_of: Vec<u16>,
    furniture_of: Vec<u16>,
    /// Wall on the vertical boundary `x` of row `y`: index `y * (width+1) + x`.
    vwall: Vec<bool>,
    /// Wall on the horizontal boundary `y` of column `x`: index `y * width + x`.
    hwall: Vec<bool>,
    node_of_cell: Vec<u32>,
    cell_of_node: Vec<u32>,
    /// Neighbour of each node in each heading, or [`NO_NODE`].
    neighbours: Vec<[u32; 4]>,
}

impl Scene {
    /// Builds a scene from its layout: derives the walls from the room map
    /// and the openings, and the navigation graph from walls and furniture,
    /// keeping only the largest connected component of walkable cells. The
    /// rooms come bare of soft furnishings ([`Scene::with_furnishings`]).
    pub fn build(
        name: String,
        grid: f32,
        width: u32,
        height: u32,
        rooms: Vec<Room>,
        furniture: Vec<Furniture>,
        openings: Vec<Opening>,
    ) -> Scene {
        let (w, h) = (width as usize, height as usize);
        let mut room_of = vec![NO_ROOM; w * h];
        for (i, r) in rooms.iter().enumerate() {
            for y in r.rect.y0..r.rect.y1 {
                for x in r.rect.x0..r.rect.x1 {
                    room_of[y as usize * w + x as usize] = i as u16;
                }
            }
        }
        let mut furniture_of = vec![u16::MAX; w * h];
        for (i, f) in furniture.iter().enumerate() {
            for y in f.rect.y0..f.rect.y1 {
                for x in f.rect.x0..f.rect.x1 {
                    furniture_of[y as usize * w + x as usize] = i as u16;
                }
            }
        }
        let room_at = |x: i64, y: i64| -> u16 {
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                NO_ROOM
            } else {
                room_of[y as usize * w + x as usize]
            }
        };
        let mut vwall = vec![false; (w + 1) * h];
        for y in 0..h {
            for x in 0..=w {
                let (a, b) = (room_at(x as i64 - 1, y as i64), room_at(x as i64, y as i64));
                vwall[y * (w + 1) + x] = a != b;
            }
        }
        let mut hwall = vec![false; w * (h + 1)];
        for y in 0..=h {
            for x in 0..w {
                let (a, b) = (room_at(x as i64, y as i64 - 1), room_at(x as i64, y as i64));
                hwall[y * w + x] = a != b;
            }
        }
        for o in &openings {
            for t in o.from..o.to {
                match o.axis {
                    Axis::Vertical => vwall[t as usize * (w + 1) + o.pos as usize] = false,
                    Axis::Horizontal => hwall[o.pos as usize * w + t as usize] = false,
                }
            }
        }
        let mut scene = Scene {
            name,
            grid,
            width,
            height,
            furnishings: vec![Furnishings::default(); rooms.len()],
            rooms,
            furniture,
            openings,
            room_of,
            furniture_of,
            vwall,
            hwall,
            node_of_cell: Vec::new(),
            cell_of_node: Vec::new(),
            neighbours: Vec::new(),
        };
        scene.build_graph();
        scene
    }

    /// The scene with `furnishings`, one per room.
    ///
    /// # Panics
    /// If their count differs from the rooms'.
    pub fn with_furnishings(mut self, furnishings: Vec<Furnishings>) -> Scene {
        assert_eq!(furnishings.len(), self.rooms.len(), "one furnishing per room");
        self.furnishings = furnishings;
        self
    }

    /// Metres of room `room`'s walls that face the outside of the building
    /// (where windows can be).
    pub fn exterior_wall_m(&self, room: usize) -> f32 {
        let r = self.rooms[room].rect;
        let outside = |x: i64, y: i64| {
            x < 0
                || y < 0
                || x >= self.width as i64
                || y >= self.height as i64
                || self.room_of[self.cell_index(x as u32, y as u32)] == NO_ROOM
        };
        let mut cells = 0;
        for x in r.x0..r.x1 {
            cells +=
                usize::from(outside(x as i64, r.y0 as i64 - 1)) + usize::from(outside(x as i64, r.y1 as i64));
        }
        for y in r.y0..r.y1 {
            cells +=
                usize::from(outside(r.x0 as i64 - 1, y as i64)) + usize::from(outside(r.x1 as i64, y as i64));
        }
        cells as f32 * self.grid
    }

    /// Whether cell `(x, y)` can be stood on (inside a room, no furniture).
    pub fn walkable(&self, x: u32, y: u32) -> bool {
        let i = self.cell_index(x, y);
        self.room_of[i] != NO_ROOM && self.furniture_of[i] == u16::MAX
    }

    /// Whether an agent can step from cell `(x, y)` one cell in `heading`
    /// (both cells walkable, no wall between them). Ignores the component
    /// filter; see [`Scene::neighbour`] for the graph.
    fn passable(&self, x: u32, y: u32, heading: Heading) -> bool {
        let (dx, dy) = heading.step();
        let (nx, ny) = (x as i64 + dx as i64, y as i64 + dy as i64);
        if nx < 0 || ny < 0 || nx >= self.width as i64 || ny >= self.height as i64 {
            return false;
        }
        let (nx, ny) = (nx as u32, ny as u32);
        if !self.walkable(x, y) || !self.walkable(nx, ny) {
            return false;
        }
        !self.wall_between(x, y, nx, ny)
    }

    /// Whether a wall separates 4-adjacent cells `(x, y)` and `(nx, ny)`.
    pub fn wall_between(&self, x: u32, y: u32, nx: u32, ny: u32) -> bool {
        if nx != x {
            self.vwall(x.max(nx), y)
        } else {
            self.hwall(x, y.max(ny))
        }
    }

    /// Wall on the vertical boundary line `x` in row `y` (`x` in `0..=width`).
    pub fn vwall(&self, x: u32, y: u32) -> bool {
        self.vwall[y as usize * (self.width as usize + 1) + x as usize]
    }

    /// Wall on the horizontal boundary line `y` in column `x` (`y` in `0..=height`).
    pub fn hwall(&self, x: u32, y: u32) -> bool {
        self.hwall[y as usize * self.width as usize + x as usize]
    }

    fn cell_index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }

    fn build_graph(&mut self) {
        let (w, h) = (self.width, self.height);
        let n_cells = (w * h) as usize;
        // Label connected components of walkable cells; keep the largest.
        let mut comp = vec![u32::MAX; n_cells];
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for start in 0..n_cells {
            let (sx, sy) = (start as u32 % w, start as u32 / w);
            if comp[start] != u32::MAX || !self.walkable(sx, sy) {
                continue;
            }
            let id = sizes.len() as u32;
            let mut size = 0u32;
            comp[start] = id;
            stack.push(start);
            while let Some(c) = stack.pop() {
                size += 1;
                let (x, y) = (c as u32 % w, c as u32 / w);
                for hd in Heading::ALL {
                    if self.passable(x, y, hd) {
                        let (dx, dy) = hd.step();
                        let n = self.cell_index((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                        if comp[n] == u32::MAX {
                            comp[n] = id;
                            stack.push(n);
                        }
                    }
                }
            }
            sizes.push(size);
        }
        // Largest component; ties go to the first found, so this is deterministic.
        let keep = (0..sizes.len()).max_by_key(|&i| (sizes[i], std::cmp::Reverse(i))).map(|i| i as u32);
        self.node_of_cell = vec![NO_NODE; n_cells];
        self.cell_of_node.clear();
        for (c, &k) in comp.iter().enumerate() {
            if Some(k) == keep {
                self.node_of_cell[c] = self.cell_of_node.len() as u32;
                self.cell_of_node.push(c as u32);
            }
        }
        self.neighbours = self
            .cell_of_node
            .iter()
            .map(|&c| {
                let (x, y) = (c % w, c / w);
                Heading::ALL.map(|hd| {
                    if self.passable(x, y, hd) {
                        let (dx, dy) = hd.step();
                        self.node_of_cell[self.cell_index((x as i32 + dx) as u32, (y as i32 + dy) as u32)]
                    } else {
                        NO_NODE
                    }
                })
            })
            .collect();
    }

    /// Number of grid nodes.
    pub fn num_nodes(&self) -> usize {
        self.cell_of_node.len()
    }

    /// Cell `(x, y)` of a node.
    pub fn node_cell(&self, node: u32) -> (u32, u32) {
        let c = self.cell_of_node[node as usize];
        (c % self.width, c / self.width)
    }

    /// The node on cell `(x, y)`, if that cell is one.
    pub fn cell_node(&self, x: u32, y: u32) -> Option<u32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let n = self.node_of_cell[self.cell_index(x, y)];
        (n != NO_NODE).then_some(n)
    }

    /// Centre of a node in metres, `(east, south)` from the scene's corner.
    pub fn node_position(&self, node: u32) -> [f32; 2] {
        let (x, y) = self.node_cell(node);
        [(x as f32 + 0.5) * self.grid, (y as f32 + 0.5) * self.grid]
    }

    /// The node one step from `node` in `heading`, or [`NO_NODE`] if blocked.
    pub fn neighbour(&self, node: u32, heading: Heading) -> u32 {
        self.neighbours[node as usize][heading.index()]
    }

    /// All four neighbours of a node, indexed by heading.
    pub fn neighbours(&self, node: u32) -> &[u32; 4] {
        &self.neighbours[node as usize]
    }

    /// Room of cell `(x, y)`, if inside the building.
    pub fn room_at(&self, x: u32, y: u32) -> Option<u16> {
        let r = self.room_of[self.cell_index(x, y)];
        (r != NO_ROOM).then_some(r)
    }

    /// Index into [`Scene::furniture`] of the box standing on cell `(x, y)`.
    pub fn furniture_index(&self, x: u32, y: u32) -> Option<u16> {
        let f = self.furniture_of[self.cell_index(x, y)];
        (f != u16::MAX).then_some(f)
    }

    /// Number of undirected navigation edges.
    pub fn num_edges(&self) -> usize {
        self.neighbours.iter().map(|n| n.iter().filter(|&&m| m != NO_NODE).count()).sum::<usize>() / 2
    }

    /// Scene extent in metres `(east, south)`.
    pub fn extent_m(&self) -> [f32; 2] {
        [self.width as f32 * self.grid, self.height as f32 * self.grid]
    }

    /// Euclidean distance between two nodes in grid steps.
    pub fn euclidean_steps(&self, a: u32, b: u32) -> f32 {
        let (ax, ay) = self.node_cell(a);
        let (bx, by) = self.node_cell(b);
        let (dx, dy) = (ax as f32 - bx as f32, ay as f32 - by as f32);
        (dx * dx + dy * dy).sqrt()
    }

    /// A stable digest of the scene's layout (geometry, furniture boxes and
    /// graph: the depth agents see and where they walk), to check that
    /// generation is deterministic across runs and machines. Surface
    /// materials, furniture kinds and soft furnishings, which change how
    /// rooms sound (and the colours of `render --rgb`, which no policy
    /// observes), are left out.
    pub fn digest(&self) -> u64 {
        let mut h = mastavn_mix::Fnv1a::new();
        let mut eat = |bytes: &[u8]| h.write(bytes);
        eat(self.name.as_bytes());
        eat(&self.grid.to_le_bytes());
        eat(&self.width.to_le_bytes());
        eat(&self.height.to_le_bytes());
        for r in &self.rooms {
            eat(&r.height.to_le_bytes());
            eat(format!("{:?}{:?}", r.kind, r.rect).as_bytes());
        }
        for f in &self.furniture {
            eat(&f.height.to_le_bytes());
            eat(format!("{:?}{:?}", f.rect, f.colour).as_bytes());
        }
        for &b in self.vwall.iter().chain(&self.hwall) {
            eat(&[b as u8]);
        }
        for n in &self.neighbours {
            for m in n {
                eat(&m.to_le_bytes());
            }
        }
        h.finish()
    }
}
