//! `ipet sync`: multi-GoPro timecode alignment and egocentric clap alignment.
//!
//! Empty until issue 5 (`ipet sync`) lands; nothing here is wired into the CLI yet.
