//! With the cargo feature `tch`: puts libtorch's folder (passed on by ipmg-infer's build
//! script as `DEP_IPMG_TORCH_LIBTORCH_LIB`) on the `ipet` binary's rpath and keeps
//! `libtorch_cuda` linked when the wheel has it, so `ipet generate --backend tch` runs
//! without LD_LIBRARY_PATH. Without the feature it does nothing.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let Ok(dir) = std::env::var("DEP_IPMG_TORCH_LIBTORCH_LIB") else {
        return;
    };
    println!("cargo:rustc-link-arg-bins=-Wl,-rpath,{dir}");
    if std::path::Path::new(&dir)
        .join("libtorch_cuda.so")
        .is_file()
    {
        println!("cargo:rustc-link-arg-bins=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
