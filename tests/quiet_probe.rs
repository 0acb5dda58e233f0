//! The library is quiet (issue 29): the GPU probe runs with `XDG_RUNTIME_DIR` naming a
//! private empty directory when it is unset or names no directory, so libwayland (called by
//! Mesa's Vulkan device-select layer and by EGL) does not print "error: XDG_RUNTIME_DIR is
//! invalid or not set in the environment"; the variable is restored afterwards. One test per
//! binary: the environment is the process's.

use std::process::Command;

#[test]
fn the_probe_gets_a_private_runtime_dir_and_restores_the_environment() {
    const VAR: &str = "XDG_RUNTIME_DIR";
    std::env::remove_var("PULSEFIT_VERBOSE");
    std::env::remove_var("PULSEFIT_TRACE");
    for before in [
        None,
        Some("/nonexistent/pulsefit-test"),
        Some("relative/dir"),
    ] {
        match before {
            Some(v) => std::env::set_var(VAR, v),
            None => std::env::remove_var(VAR),
        }
        let seen = pulsefit::gpu::with_runtime_dir(|| std::env::var(VAR).ok());
        let dir = std::path::PathBuf::from(seen.expect("set during the probe"));
        assert!(dir.is_absolute(), "{dir:?}");
        assert!(!dir.exists(), "{dir:?} removed after the probe");
        assert_eq!(std::env::var(VAR).ok().as_deref(), before, "restored");
        // during the probe the directory exists, is empty and only ours
        pulsefit::gpu::with_runtime_dir(|| {
            let d = std::path::PathBuf::from(std::env::var(VAR).unwrap());
            assert!(d.is_dir());
            assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0);
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                assert_eq!(
                    std::fs::metadata(&d).unwrap().permissions().mode() & 0o777,
                    0o700
                );
            }
        });
    }
    // a usable one is left alone
    let d = tempfile::tempdir().unwrap();
    std::env::set_var(VAR, d.path());
    let seen = pulsefit::gpu::with_runtime_dir(|| std::env::var(VAR).unwrap());
    assert_eq!(std::path::Path::new(&seen), d.path());
    // asked for verbose output: the drivers may speak
    std::env::remove_var(VAR);
    std::env::set_var("PULSEFIT_VERBOSE", "1");
    assert_eq!(
        pulsefit::gpu::with_runtime_dir(|| std::env::var(VAR).ok()),
        None
    );
    std::env::remove_var("PULSEFIT_VERBOSE");

    // through the binary: no driver diagnostics on stderr with an unusable runtime dir (on
    // machines whose Vulkan loader has Mesa's device-select layer this printed twice)
    let out = tempfile::tempdir().unwrap();
    let rec = out.path().join("r.npy");
    let json = out.path().join("f.json");
    let st = Command::new(env!("CARGO_BIN_EXE_pulsefit"))
        .args([
            "synth",
            "--preset",
            "healthy",
            "--duration",
            "2",
            "--out",
            &rec.display().to_string(),
        ])
        .status()
        .unwrap();
    assert!(st.success());
    for runtime in [None, Some("/nonexistent")] {
        // --backend auto: the probe runs
        let mut c = Command::new(env!("CARGO_BIN_EXE_pulsefit"));
        c.args([
            "fit",
            &rec.display().to_string(),
            "--json",
            &json.display().to_string(),
        ]);
        c.args(["--model", "rotation,mesh", "--quiet", "--force"]);
        c.env_remove(VAR);
        if let Some(r) = runtime {
            c.env(VAR, r);
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(!err.contains(VAR), "{err}");
    }
}
