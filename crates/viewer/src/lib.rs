//! `ipet view` / `ipet render`: the egui/wgpu viewer and the headless renderer.
//!
//! - [`data`]: layers loaded from session folders, datasets, keypoint / fit / generated npz
//!   and glTF files, on one timeline aligned by time.
//! - [`camera`]: capture cameras (with OpenCV distortion, applied per vertex in the shaders)
//!   and orbit cameras.
//! - [`scene`]: per-frame draw lists (skeletons coloured left/right, meshes, grid, trails,
//!   2D detections and masks).
//! - [`render`]: wgpu pipelines, offscreen targets, the headless device (Vulkan/lavapipe,
//!   then GL/EGL).
//! - [`figure`]: `ipet render`: grids of layers x frames to PNG, videos through ffmpeg.
//! - [`app`]: `ipet view`: the interactive eframe application.

pub mod app;
pub mod backdrop;
pub mod camera;
pub mod data;
pub mod error;
pub mod figure;
pub mod gltf_play;
pub mod mesh;
pub mod overlay;
pub mod render;
pub mod scene;
pub mod stats;
pub mod style;

pub use error::{Result, ViewerError};
