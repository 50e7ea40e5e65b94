//! The deployment side of `mastavn`: the launcher that runs a learner and its actor
//! processes ([`launcher`]) and the end-to-end benchmark of such a run ([`bench`]). The
//! binary (`src/main.rs`) parses the command line and prints.

pub mod bench;
pub mod launcher;
