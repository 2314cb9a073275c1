//! `ipet triangulate`: robust multi-view triangulation, RTS smoothing, skeletal refinement.
//!
//! Empty until issue 3 lands; nothing here is wired into the CLI yet.
