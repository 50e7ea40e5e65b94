//! Acoustics (being written).
