//! `ipet generate`: dog motion from human motion and audio through ONNX Runtime.
//!
//! Empty until issue 8 lands; nothing here is wired into the CLI yet.
