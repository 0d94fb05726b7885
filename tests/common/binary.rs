//! The `miprad` binary as a user runs it: arguments, environment, X display and a memory limit.

use std::ffi::{OsStr, OsString};
use std::os::unix::process::ExitStatusExt;
use std::process::Command;

/// One run of the binary, built up like a `Command`: [`Miprad::output`] runs it to the end,
/// [`Miprad::command`] gives the `Command` to spawn it.
#[derive(Clone, Debug, Default)]
pub struct Miprad {
    args: Vec<OsString>,
    /// Variables to set (`Some`) or remove (`None`).
    env: Vec<(OsString, Option<OsString>)>,
    vmem_kb: Option<u64>,
}

impl Miprad {
    pub fn new() -> Miprad {
        Miprad::default()
    }

    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Miprad {
        self.args.push(arg.as_ref().to_owned());
        self
    }

    pub fn args<I, S>(mut self, args: I) -> Miprad
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args
            .extend(args.into_iter().map(|a| a.as_ref().to_owned()));
        self
    }

    /// Sets the variables `(name, value)`.
    pub fn envs(mut self, vars: &[(&str, &str)]) -> Miprad {
        for (k, v) in vars {
            self.env.push((k.into(), Some(v.into())));
        }
        self
    }

    /// Runs on the X display `display`, or with none; never on Wayland.
    pub fn display(mut self, display: Option<&str>) -> Miprad {
        self.env.push(("WAYLAND_DISPLAY".into(), None));
        self.env
            .push(("DISPLAY".into(), display.map(OsString::from)));
        self
    }

    /// Runs under `ulimit -v kb` (through `sh`).
    pub fn memory_limit_kb(mut self, kb: u64) -> Miprad {
        self.vmem_kb = Some(kb);
        self
    }

    /// The command that runs it.
    pub fn command(&self) -> Command {
        let bin = env!("CARGO_BIN_EXE_miprad");
        let mut cmd = match self.vmem_kb {
            Some(kb) => {
                let mut c = Command::new("sh");
                c.arg("-c")
                    .arg(format!("ulimit -v {kb} && exec \"$0\" \"$@\""))
                    .arg(bin);
                c
            }
            None => Command::new(bin),
        };
        cmd.args(&self.args);
        for (k, v) in &self.env {
            match v {
                Some(v) => cmd.env(k, v),
                None => cmd.env_remove(k),
            };
        }
        cmd
    }

    /// Runs it to the end: `(exit code, or minus the signal that ended it; stdout; stderr)`.
    pub fn output(&self) -> (i32, String, String) {
        let out = self.command().output().expect("run miprad");
        let code = out
            .status
            .code()
            .unwrap_or_else(|| -out.status.signal().unwrap_or(0));
        (
            code,
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }
}

/// `miprad args...` run to the end: see [`Miprad::output`].
pub fn miprad<I, S>(args: I) -> (i32, String, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    Miprad::new().args(args).output()
}
