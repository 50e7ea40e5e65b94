//! The four headings an agent can face, as degrees counter-clockwise from
//! north seen from above: 0° north (row − 1), 90° west, 180° south, 270° east.
//! TURN_LEFT adds 90°, TURN_RIGHT subtracts 90°. A leaf module: the scene's
//! passability and the navigation graph both read headings.

use serde::{Deserialize, Serialize};

/// One of the four headings; see the module docs for the convention.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "u32", into = "u32")]
pub struct Heading(u8);

impl Heading {
    /// North, west, south, east, in index order.
    pub const ALL: [Heading; 4] = [Heading(0), Heading(1), Heading(2), Heading(3)];

    /// From an index 0..4 (degrees / 90).
    pub fn from_index(i: usize) -> Heading {
        Heading((i % 4) as u8)
    }

    /// From degrees; `None` unless a multiple of 90 (any sign).
    pub fn from_degrees(deg: i64) -> Option<Heading> {
        (deg % 90 == 0).then(|| Heading((deg / 90).rem_euclid(4) as u8))
    }

    /// Index 0..4.
    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// Degrees counter-clockwise from north.
    pub fn degrees(self) -> u32 {
        self.0 as u32 * 90
    }

    /// The heading after TURN_LEFT.
    pub fn left(self) -> Heading {
        Heading((self.0 + 1) % 4)
    }

    /// The heading after TURN_RIGHT.
    pub fn right(self) -> Heading {
        Heading((self.0 + 3) % 4)
    }

    /// Cell offset `(dx, dy)` of one step forward.
    pub fn step(self) -> (i32, i32) {
        match self.0 {
            0 => (0, -1),
            1 => (-1, 0),
            2 => (0, 1),
            _ => (1, 0),
        }
    }

    /// Fewest 90° turns from `self` to `other` (0, 1 or 2).
    pub fn turns_to(self, other: Heading) -> u32 {
        let d = (other.0 + 4 - self.0) % 4;
        if d == 3 {
            1
        } else {
            d as u32
        }
    }
}

impl TryFrom<u32> for Heading {
    type Error = String;
    fn try_from(deg: u32) -> Result<Self, String> {
        Heading::from_degrees(deg as i64)
            .filter(|_| deg < 360)
            .ok_or_else(|| format!("heading {deg} is not one of 0, 90, 180, 270"))
    }
}

impl From<Heading> for u32 {
    fn from(h: Heading) -> u32 {
        h.degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_turn_and_step_consistently() {
        for h in Heading::ALL {
            assert_eq!(h.left().right(), h);
            assert_eq!(h.left().left().left().left(), h);
            let (dx, dy) = h.step();
            let (lx, ly) = h.left().step();
            // Seen from above with y pointing south, turning left rotates
            // the step vector (dx, dy) to (dy, -dx).
            assert_eq!((lx, ly), (dy, -dx));
            assert_eq!(h.turns_to(h.left()), 1);
            assert_eq!(h.turns_to(h.right()), 1);
            assert_eq!(h.turns_to(h.left().left()), 2);
        }
        assert_eq!(Heading::from_degrees(-90), Some(Heading::from_index(3)));
        assert_eq!(Heading::from_degrees(45), None);
        assert_eq!(Heading::from_index(1).step(), (-1, 0));
    }
}
