//! The `miprad` binary: the command line lives in [`cli`].

mod cli;

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so `miprad info x.obj | head` would panic in println!; restore the
    // default action and end quietly like any Unix tool when the reader goes away.
    // SAFETY: called first thing, before any thread exists; SIG_DFL is always valid.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    cli::main()
}
