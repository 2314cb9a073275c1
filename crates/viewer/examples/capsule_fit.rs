//! Write `<session>/fit/dog.npz` in the fit stage's format (vertices (F,V,3) float32, faces
//! (M,3) uint32, keypoints (F,20,3)) from capsules around `gt/dog.npz`: a mesh layer for
//! benchmarks and demos while no fitted body model is at hand.
//!
//! `cargo run --release -p viewer --example capsule_fit -- <session> [radius_m]`

use ipet_core::npz::NpzIn;
use ndarray::{Array2, Array3};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let session = PathBuf::from(
        args.next()
            .ok_or("usage: capsule_fit <session> [radius_m]")?,
    );
    let radius: f32 = match args.next() {
        Some(r) => r.parse()?,
        None => 0.035,
    };
    let dog =
        NpzIn::open(&session.join("gt/dog.npz"))?.f32("keypoints", &[None, Some(20), Some(3)])?;
    let frames: Vec<Vec<[f32; 3]>> = (0..dog.shape()[0])
        .map(|f| {
            (0..20)
                .map(|j| [dog[[f, j, 0]], dog[[f, j, 1]], dog[[f, j, 2]]])
                .collect()
        })
        .collect();
    let refs: Vec<&[[f32; 3]]> = frames.iter().map(|v| v.as_slice()).collect();
    let m = viewer::mesh::capsule_sequence(&refs, &ipet_core::Skeleton::dog().bones(), radius);
    let v = Array3::from_shape_vec(
        (m.frames, m.verts, 3),
        m.positions.iter().flatten().copied().collect(),
    )?;
    let f = Array2::from_shape_vec(
        (m.faces.len(), 3),
        m.faces.iter().flatten().copied().collect::<Vec<u32>>(),
    )?;
    let k: Array3<f32> = dog.into_dimensionality()?;
    let out = session.join("fit/dog.npz");
    ipet_core::fsutil::write_atomic(&out, |file| {
        let mut w = ndarray_npy::NpzWriter::new(std::io::BufWriter::new(file));
        w.add_array("vertices", &v).map_err(std::io::Error::other)?;
        w.add_array("faces", &f).map_err(std::io::Error::other)?;
        w.add_array("keypoints", &k)
            .map_err(std::io::Error::other)?;
        let inner = w.finish().map_err(std::io::Error::other)?;
        inner.into_inner().map_err(|e| e.into_error())?;
        Ok(())
    })?;
    println!(
        "wrote {} ({} frames, {} vertices, {} faces)",
        out.display(),
        m.frames,
        m.verts,
        m.faces.len()
    );
    Ok(())
}
