//! The folder layouts `host-sim synth --layout` writes: the TUM RGB-D layout (the default,
//! see the parent module), and the published layouts of Virtual KITTI 2.0 and KITTI
//! odometry, so that the dataset readers and `host-sim tables` run on data made here.
//!
//! # `--layout tum`
//! `OUT/scene_KK/COND/` (see the parent module). This is also an ETHL root in the nested
//! layout: `ethl:OUT/scene_05/global` reads it, with the positive-`fy` camera of its
//! `camera.txt`, and `host-sim tables --kind ethl --dataset-root OUT` finds every scene.
//!
//! # `--layout vkitti` (Virtual KITTI 2.0)
//! ```text
//! OUT/SceneKK/COND/frames/rgb/Camera_0/rgb_00000.png      colour (PNG; the published files are JPEG)
//! OUT/SceneKK/COND/frames/depth/Camera_0/depth_00000.png  16-bit, centimetres, 0 = none
//! OUT/SceneKK/COND/intrinsic.txt   `frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]`
//! OUT/SceneKK/COND/extrinsic.txt   `frame cameraID r1,1 r1,2 r1,3 t1 ... 0 0 0 1`
//! ```
//! Both text files have the published header line and one line per frame for camera 0 only;
//! the extrinsic matrix is world to camera, row-major. The canonical `static` lighting is
//! written as `overcast`, Virtual KITTI's canonical condition; the other names are kept.
//! Depth is the TUM value rounded to centimetres (beyond 655.35 m it is 0, as in TUM).
//!
//! # `--layout kitti` (KITTI odometry)
//! ```text
//! OUT/sequences/KK/image_0/000000.png   left camera, 8-bit gray
//! OUT/sequences/KK/image_1/000000.png   right camera: moved by the baseline along x
//! OUT/sequences/KK/calib.txt            P0..P3 and Tr, 12 numbers each in `%e` (12 decimals)
//! OUT/sequences/KK/times.txt            `%e` (6 decimals), frame i at i / 30 s
//! OUT/poses/KK.txt                      camera 0 to world, 12 numbers in `%e` (6 decimals)
//! ```
//! Only the first condition's lighting is rendered (KITTI's Light and Dark conditions are
//! the reader's affine maps of these images). `P2` and `P3` repeat `P0` and `P1` (there are
//! no colour cameras) and `Tr` is the identity. The baseline is [`kitti_baseline`]: an
//! indoor scene is much nearer than a street, so KITTI's 0.54 m would put its disparities
//! far beyond the block matcher's 64.

use super::render::{render_conditions, render_conditions_shifted};
use super::{frame_file_name, link_or_copy, remove_if_present, write_text, Condition, Scene};
use crate::data::camera::Camera;
use crate::data::image::{write_depth, write_gray, write_rgb, DepthImage};
use crate::{Pose, Result};
use std::path::{Path, PathBuf};

/// The folder layout of `host-sim synth`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Layout {
    /// TUM RGB-D (also an ETHL root in the nested layout).
    #[default]
    Tum,
    /// Virtual KITTI 2.0.
    Vkitti,
    /// KITTI odometry (stereo).
    Kitti,
}

/// C's `%.{prec}e`, as KITTI's files are written: `7.188560000000e+02`.
pub fn c_exp(v: f64, prec: usize) -> String {
    let s = format!("{v:.prec$e}");
    let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
    let e: i32 = e.parse().unwrap_or(0);
    format!(
        "{m}e{}{:02}",
        if e < 0 { '-' } else { '+' },
        e.unsigned_abs()
    )
}

/// The Virtual KITTI folder name of a rendered condition: `static` is `overcast`.
pub fn vkitti_condition_name(c: &Condition) -> String {
    match c.name().as_str() {
        "static" => "overcast".to_string(),
        other => other.to_string(),
    }
}

/// Nearest depth a camera path allows (m): furniture is kept this far away.
const NEAREST_M: f64 = 0.7;
/// Disparity of the nearest point in the KITTI layout (px): within the matcher's 64.
const NEAREST_DISPARITY_PX: f64 = 48.0;

/// The stereo baseline of the KITTI layout (m): a disparity of 48 px at 0.7 m (the nearest
/// the camera path gets to furniture) for the stored images' `fx`: `b = 48 * 0.7 / fx`.
pub fn kitti_baseline(camera: &Camera) -> f64 {
    NEAREST_DISPARITY_PX * NEAREST_M / camera.fx
}

/// The conditions a layout renders: all, or for KITTI the first.
pub(crate) fn rendered(layout: Layout, conditions: &[Condition]) -> &[Condition] {
    match layout {
        Layout::Kitti => &conditions[..conditions.len().min(1)],
        _ => conditions,
    }
}

/// Row-major 3 x 4 of a pose.
fn rows_3x4(p: &Pose) -> [f64; 12] {
    let m = p.to_homogeneous();
    core::array::from_fn(|k| m[(k / 4, k % 4)])
}

fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| crate::Error::io(path, e))
}

/// The folders scene `k` is written to (one per condition; KITTI: the sequence folder),
/// after writing its text files.
pub(crate) fn start_scene(
    layout: Layout,
    out: &Path,
    k: usize,
    scene: &Scene,
    frames: usize,
    conditions: &[Condition],
) -> Result<Vec<PathBuf>> {
    let cam = scene.camera();
    match layout {
        Layout::Tum => {
            let dirs: Vec<PathBuf> = conditions
                .iter()
                .map(|c| out.join(format!("scene_{k:02}")).join(c.name()))
                .collect();
            for (dir, c) in dirs.iter().zip(conditions) {
                let label = format!("scene_{k:02}/{}", c.name());
                super::write_sequence_files(dir, scene, frames, &label)?;
            }
            Ok(dirs)
        }
        Layout::Vkitti => {
            let mut dirs = Vec::new();
            for c in conditions {
                let dir = out
                    .join(format!("Scene{k:02}"))
                    .join(vkitti_condition_name(c));
                create_dir(&dir.join("frames/rgb/Camera_0"))?;
                create_dir(&dir.join("frames/depth/Camera_0"))?;
                let mut intr = String::from("frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]\n");
                let mut extr = String::from(
                    "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1\n",
                );
                for i in 0..frames {
                    intr += &format!("{i} 0 {} {} {} {}\n", cam.fx, cam.fy, cam.cx, cam.cy);
                    let nums: Vec<String> = rows_3x4(&scene.pose(i).inverse())
                        .iter()
                        .map(f64::to_string)
                        .collect();
                    extr += &format!("{i} 0 {} 0 0 0 1\n", nums.join(" "));
                }
                write_text(&dir.join("intrinsic.txt"), &intr)?;
                write_text(&dir.join("extrinsic.txt"), &extr)?;
                dirs.push(dir);
            }
            Ok(dirs)
        }
        Layout::Kitti => {
            let name = format!("{k:02}");
            let dir = out.join("sequences").join(&name);
            create_dir(&dir.join("image_0"))?;
            create_dir(&dir.join("image_1"))?;
            create_dir(&out.join("poses"))?;
            let b = kitti_baseline(&cam);
            let p = |tx: f64| {
                [
                    cam.fx, 0.0, cam.cx, tx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
                ]
            };
            let line = |key: &str, v: &[f64]| {
                let nums: Vec<String> = v.iter().map(|&x| c_exp(x, 12)).collect();
                format!("{key}: {}\n", nums.join(" "))
            };
            let identity = rows_3x4(&Pose::identity());
            let calib = line("P0", &p(0.0))
                + &line("P1", &p(-cam.fx * b))
                + &line("P2", &p(0.0))
                + &line("P3", &p(-cam.fx * b))
                + &line("Tr", &identity);
            write_text(&dir.join("calib.txt"), &calib)?;
            let (mut times, mut poses) = (String::new(), String::new());
            for i in 0..frames {
                times += &format!("{}\n", c_exp(Scene::timestamp(i), 6));
                let nums: Vec<String> = rows_3x4(&scene.pose(i))
                    .iter()
                    .map(|&v| c_exp(v, 6))
                    .collect();
                poses += &(nums.join(" ") + "\n");
            }
            write_text(&dir.join("times.txt"), &times)?;
            write_text(&out.join("poses").join(format!("{name}.txt")), &poses)?;
            Ok(vec![dir])
        }
    }
}

/// Renders frame `i` of `scene` and writes it into the folders of [`start_scene`].
pub(crate) fn write_frame(
    layout: Layout,
    dirs: &[PathBuf],
    scene: &Scene,
    i: usize,
    conditions: &[Condition],
) -> Result<()> {
    match layout {
        Layout::Tum => {
            let frame = render_conditions(scene, i, conditions);
            let name = frame_file_name(i);
            for (dir, img) in dirs.iter().zip(&frame.rgb) {
                write_rgb(&dir.join("rgb").join(&name), img)?;
            }
            let first = dirs[0].join("depth").join(&name);
            remove_if_present(&first)?;
            write_depth(&first, &frame.depth)?;
            for dir in &dirs[1..] {
                link_or_copy(&first, &dir.join("depth").join(&name))?;
            }
        }
        Layout::Vkitti => {
            let frame = render_conditions(scene, i, conditions);
            let cm = DepthImage {
                width: frame.depth.width,
                height: frame.depth.height,
                data: frame
                    .depth
                    .data
                    .iter()
                    .map(|&v| ((u32::from(v) + 25) / 50) as u16)
                    .collect(),
            };
            for (dir, img) in dirs.iter().zip(&frame.rgb) {
                write_rgb(
                    &dir.join(format!("frames/rgb/Camera_0/rgb_{i:05}.png")),
                    img,
                )?;
            }
            let depth = |dir: &Path| dir.join(format!("frames/depth/Camera_0/depth_{i:05}.png"));
            remove_if_present(&depth(&dirs[0]))?;
            write_depth(&depth(&dirs[0]), &cm)?;
            for dir in &dirs[1..] {
                link_or_copy(&depth(&dirs[0]), &depth(dir))?;
            }
        }
        Layout::Kitti => {
            let b = kitti_baseline(&scene.camera());
            let left = render_conditions(scene, i, conditions);
            let right = render_conditions_shifted(scene, i, conditions, b);
            for (view, f) in [("image_0", &left), ("image_1", &right)] {
                let path = dirs[0].join(view).join(format!("{i:06}.png"));
                write_gray(&path, &f.rgb[0].to_gray())?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_formats_and_names() {
        assert_eq!(c_exp(718.856, 12), "7.188560000000e+02");
        assert_eq!(c_exp(-0.01198459927713, 12), "-1.198459927713e-02");
        assert_eq!(c_exp(0.0, 6), "0.000000e+00");
        let stat = Condition::parse("static").unwrap();
        assert_eq!(vkitti_condition_name(&stat), "overcast");
        let g = Condition::parse("global").unwrap();
        assert_eq!(vkitti_condition_name(&g), "global");
        let p = Pose::from_parts(
            nalgebra::Translation3::new(1.0, 2.0, 3.0),
            nalgebra::UnitQuaternion::identity(),
        );
        assert_eq!(
            rows_3x4(&p),
            [1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0]
        );
        let cam = Camera::pinhole(240.0, 240.0, 159.5, 59.5);
        assert!((kitti_baseline(&cam) - 0.14).abs() < 1e-12);
    }
}
