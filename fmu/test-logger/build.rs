//! Compiles the variadic C logger.
fn main() {
    println!("cargo:rerun-if-changed=src/logger.c");
    cc::Build::new()
        .file("src/logger.c")
        .warnings(true)
        .compile("ofpid_fmu_test_logger");
}
