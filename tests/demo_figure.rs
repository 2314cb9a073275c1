//! `make demo`'s dog figure (issue 18: "the dog is hard to find"): the demo session rendered
//! with `--focus dog` — the dog's drawn pixels span at least 5 % of the tile, measured from the
//! PNG itself (the bounding box of the pixels that are not background).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, synth, text};

#[test]
fn demo_dog_figure_shows_the_dog_large() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("dataset");
    // the demo's own data (Makefile `demo`): 2 sessions x 10 s, seed 1
    synth(&ds, &["--sessions", "2", "--seconds", "10", "--seed", "1"]);
    let s = ds.join("sessions/s0001");
    let o = ipet(&["-q", "triangulate", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let png = dir.path().join("dog.png");
    let (w, h) = (640u32, 360u32);
    let o = ipet(&[
        "-q",
        "render",
        s.to_str().unwrap(),
        "--layers",
        "triangulated",
        "--focus",
        "dog",
        "--frames",
        "0,30,60",
        "--no-grid",
        "--no-labels",
        "--size",
        "640x360",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let img = image::open(&png).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (3 * w, h));
    for tile in 0..3 {
        // with the grid and labels off every drawn pixel is the dog (the only layer)
        let (mut lo, mut hi) = ([u32::MAX; 2], [0u32; 2]);
        let mut n = 0;
        for y in 0..h {
            for x in tile * w..(tile + 1) * w {
                let p = img.get_pixel(x, y);
                let bg = [24i32, 26, 32];
                if (0..3).any(|i| (i32::from(p[i]) - bg[i]).abs() > 40) {
                    n += 1;
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x), hi[1].max(y)];
                }
            }
        }
        assert!(n > 200, "tile {tile}: {n} dog pixels");
        let frac = f64::from((hi[0] - lo[0]) * (hi[1] - lo[1])) / f64::from(w * h);
        eprintln!(
            "tile {tile}: the dog spans {:.1} % of the tile",
            frac * 100.0
        );
        assert!(
            frac >= 0.05,
            "tile {tile}: the dog spans {:.1} % of the tile",
            frac * 100.0
        );
    }
}
