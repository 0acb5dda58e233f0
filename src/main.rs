//! The `pulsefit` binary: parse the command line, run it (src/cli/, one file per
//! subcommand), and map the outcome to an exit code: 0 done, 2 a refusal of the input,
//! 1 a failure of the work or a bug (one `error:` line, never a backtrace).

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    // (the GPU probe keeps the drivers quiet itself: gpu::with_runtime_dir)
    let args = match cli::Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // A panic is a bug: one line on stderr and exit 1, never a backtrace dump. The hook only
    // keeps the message: a panic caught on purpose (the wav decoder's guard) prints nothing.
    static PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut p) = PANIC.lock() {
            *p = Some(format!("{}{at}", msg.replace('\n', " ")));
        }
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| cli::run(args))) {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {}", cli::one_line(&e));
            ExitCode::from(if cli::is_input_error(&e) { 2 } else { 1 })
        }
        Err(_) => {
            let what = PANIC
                .lock()
                .ok()
                .and_then(|p| p.clone())
                .unwrap_or_default();
            eprintln!("error: internal error: {what}");
            ExitCode::from(1)
        }
    }
}
