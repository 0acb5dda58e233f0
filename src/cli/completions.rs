//! `pulsefit completions SHELL` and `pulsefit man`: shell completion scripts and the man
//! page, generated from the same clap definitions the parser uses.

use anyhow::Result;
use clap::CommandFactory;

/// Print the completion script of a shell (e.g. `pulsefit completions bash > pulsefit.bash`)
#[derive(clap::Args)]
pub struct CompletionsArgs {
    /// The shell
    #[arg(value_enum)]
    shell: clap_complete::Shell,
}

/// Print the man page (roff), e.g. `pulsefit man > pulsefit.1`
#[derive(clap::Args)]
pub struct ManArgs {}

pub fn completions(a: CompletionsArgs) -> Result<()> {
    let mut cmd = super::Cli::command();
    let mut buf = Vec::new();
    clap_complete::generate(a.shell, &mut cmd, "pulsefit", &mut buf);
    emit(&buf)
}

pub fn man(_: ManArgs) -> Result<()> {
    let cmd = super::Cli::command();
    let mut buf = Vec::new();
    clap_mangen::Man::new(cmd).render(&mut buf)?;
    emit(&buf)
}

/// Write to stdout; a closed pipe (`| head`) ends quietly.
fn emit(buf: &[u8]) -> Result<()> {
    use std::io::Write as _;
    if let Err(e) = std::io::stdout().write_all(buf) {
        super::out::quiet_exit(e);
    }
    Ok(())
}
