//! `mastavn episodes`.

use anyhow::Result;

use mastavn_sim::set::SceneStore;
use mastavn_sim::{EpisodeSet, EpisodeSpec, SceneSet};

use crate::cli::EpisodesArgs;

pub fn run(a: EpisodesArgs) -> Result<()> {
    let set: SceneSet = a.set.into();
    let spec =
        EpisodeSpec { set, split: a.split.into(), sounds: a.sounds.into(), seed: a.seed, agents: a.agents };
    let eps = EpisodeSet::generate(&SceneStore::new(set), spec, a.count)?;
    eps.save(&a.out)?;
    println!("wrote {} episodes to {}", eps.episodes.len(), a.out.display());
    Ok(())
}
