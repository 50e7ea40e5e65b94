//! `mastavn render`.

use anyhow::Result;

use mastavn_sim::draw::{write_depth_png, write_png, PngColour};
use mastavn_sim::set::SceneStore;
use mastavn_sim::vision::{pose_from_user, render};
use mastavn_sim::{Camera, SceneSet};

use crate::cli::RenderArgs;

pub fn run(a: RenderArgs) -> Result<()> {
    let set: SceneSet = a.set.into();
    let index = set.scene_index(&a.scene)?;
    let camera = Camera { width: a.size, height: a.size, hfov_deg: a.hfov, ..Camera::default() };
    camera.validate()?;
    if !(a.hfov > 0.0 && a.hfov < 180.0) {
        anyhow::bail!("--hfov {} must be in (0, 180) degrees", a.hfov);
    }
    let store = SceneStore::new(set);
    let scene = store.get(index);
    let pose = pose_from_user(scene, a.node, a.heading)?;
    let mut depth = vec![0.0; camera.pixels()];
    let mut rgb = vec![0u8; camera.pixels() * 3];
    render(scene, &camera, pose, &mut depth, a.rgb.is_some().then_some(&mut rgb[..]));
    write_depth_png(&a.out, camera.width, camera.height, &depth)?;
    println!("wrote {}", a.out.display());
    if let Some(path) = &a.rgb {
        write_png(path, camera.width, camera.height, PngColour::Rgb, &rgb)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
