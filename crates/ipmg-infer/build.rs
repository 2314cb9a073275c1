//! With the `tch` feature: puts libtorch's folder (the `torch/lib` of the torch wheel that
//! torch-sys built against, from its `DEP_TCH_LIBTORCH_LIB`) on the rpath of this crate's
//! tests and examples, keeps `libtorch_cuda` linked when the wheel has it (else
//! `--as-needed` drops it and libtorch never sees CUDA), and passes the folder on to the
//! `ipet` binary's build script as `DEP_IPMG_TORCH_LIBTORCH_LIB`. Without the feature it
//! does nothing.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_TCH").is_none() {
        return;
    }
    let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        return;
    };
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    if std::path::Path::new(&dir)
        .join("libtorch_cuda.so")
        .is_file()
    {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
    println!("cargo:libtorch_lib={dir}");
}
