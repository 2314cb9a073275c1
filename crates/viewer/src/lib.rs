//! `ipet view` / `ipet render`: the egui/wgpu viewer and headless renderer.
//!
//! Empty until issue 4 lands; nothing here is wired into the CLI yet.
