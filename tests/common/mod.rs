//! What the integration tests of the `mastavn` binary share: a scratch directory and the
//! tiny training config their runs start from.

// Each test crate uses its own part of this module.
#![allow(dead_code)]

use std::path::PathBuf;

/// A scratch directory under the system's temp dir, emptied when made and removed on drop.
pub struct TempDir {
    path: PathBuf,
    /// The tag it was made with (unique within a test crate).
    pub tag: String,
}

impl TempDir {
    /// `mastavn-{prefix}-{tag}-{pid}`, empty.
    pub fn new(prefix: &str, tag: &str) -> Self {
        let path = std::env::temp_dir().join(format!("mastavn-{prefix}-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap();
        TempDir { path, tag: tag.to_string() }
    }

    /// The path of `name` inside it.
    pub fn path(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// [`TempDir::path`] as a string, for command lines.
    pub fn file(&self, name: &str) -> String {
        self.path(name).to_string_lossy().into_owned()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// A tiny config: 16 kHz scenes, 32 px depth, a 16-wide MAST, 2 envs × 8 steps per actor,
/// so each update is quick; `extra` is appended after its last table (`[eval]`).
pub fn tiny(extra: &str) -> String {
    format!(
        r#"
seed = 5
total_env_steps = 96
rollout_steps = 8

[env]
set = "mp3d-like"
scenes = 1
agents = 2
envs = 2
image_size = 32
max_steps = 40

[model.mast]
d_model = 16
heads = 2
mlp_hidden = 16
depth_patch = 8

[ppo]
epochs = 1

[eval]
episodes = 0
{extra}"#
    )
}
