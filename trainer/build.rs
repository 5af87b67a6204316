//! With the `mujoco` feature: compile the C shim against the installed MuJoCo headers and link
//! libmujoco. Without it: nothing (the default build needs no MuJoCo).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "mujoco")]
    {
        println!("cargo:rerun-if-changed=csrc/pucl_mujoco.c");
        cc::Build::new()
            .file("csrc/pucl_mujoco.c")
            .std("c11")
            .warnings(true)
            .compile("pucl_mujoco");
        // Debian's libmujoco-dev puts libmujoco.so on the default search path.
        if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
            println!("cargo:rustc-link-search=native={dir}");
        }
        println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
        println!("cargo:rustc-link-lib=dylib=mujoco");
    }
}
