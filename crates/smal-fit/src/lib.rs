//! `ipet fit`: linear-blend-skinning body models and model fitting to 3D keypoints.
//!
//! Empty until issue 6 lands; nothing here is wired into the CLI yet.
