//! A [`World`]: one scene set with its rendered-view caches, shared by every
//! environment of a process behind an `Arc`.

use std::sync::{Arc, OnceLock};

use crate::error::SimError;
use crate::hearing::Hearing;
use crate::scene::Scene;
use crate::set::{SceneSet, SceneStore};
use crate::vision::{Camera, ViewCache};

/// Scenes of one set plus their view caches.
pub struct World {
    store: SceneStore,
    camera: Camera,
    views: Vec<OnceLock<ViewCache>>,
    hearing: Option<Arc<dyn Hearing>>,
}

impl World {
    /// A world over `set` seen through `camera`.
    pub fn new(set: SceneSet, camera: Camera) -> Result<Arc<World>, SimError> {
        World::from_store(SceneStore::new(set), camera)
    }

    /// A world over a store (e.g. [`SceneStore::with_scenes`]).
    pub fn from_store(store: SceneStore, camera: Camera) -> Result<Arc<World>, SimError> {
        World::build(store, camera, None)
    }

    /// A world whose agents also hear, through `hearing`.
    pub fn with_hearing(
        store: SceneStore,
        camera: Camera,
        hearing: Arc<dyn Hearing>,
    ) -> Result<Arc<World>, SimError> {
        World::build(store, camera, Some(hearing))
    }

    fn build(
        store: SceneStore,
        camera: Camera,
        hearing: Option<Arc<dyn Hearing>>,
    ) -> Result<Arc<World>, SimError> {
        camera.validate()?;
        let views = (0..store.len()).map(|_| OnceLock::new()).collect();
        Ok(Arc::new(World { store, camera, views, hearing }))
    }

    /// What makes agents hear, if anything.
    pub fn hearing(&self) -> Option<&Arc<dyn Hearing>> {
        self.hearing.as_ref()
    }

    /// The scene set.
    pub fn set(&self) -> SceneSet {
        self.store.set()
    }

    /// The scene store.
    pub fn store(&self) -> &SceneStore {
        &self.store
    }

    /// The camera every view uses.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Scene `index` (generated on first use).
    pub fn scene(&self, index: usize) -> &Arc<Scene> {
        self.store.get(index)
    }

    /// The view cache of scene `index`.
    pub fn views(&self, index: usize) -> &ViewCache {
        self.views[index].get_or_init(|| ViewCache::new(self.scene(index), self.camera))
    }
}
