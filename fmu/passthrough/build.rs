//! Compiles the pass-through FMU into `$OUT_DIR/Passthrough.so` with the C compiler `cc` finds.
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=src/passthrough.c");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    let compiler = cc::Build::new().get_compiler();
    let status = compiler
        .to_command()
        .args(["-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-o"])
        .arg(out.join("Passthrough.so"))
        .arg("src/passthrough.c")
        .status()
        .expect("run the C compiler");
    assert!(status.success(), "compiling src/passthrough.c failed");
}
