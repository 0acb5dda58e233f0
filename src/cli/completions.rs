//! `pulsefit completions SHELL` and `pulsefit man`: shell completion scripts and the man
//! page (every subcommand in one page, or one page each with `--dir`), generated from the
//! same clap definitions the parser uses.

use std::path::PathBuf;

use anyhow::{anyhow, Result};
use clap::CommandFactory;

/// Print the completion script of a shell
///
/// bash: mkdir -p ~/.local/share/bash-completion/completions && pulsefit completions bash >
/// ~/.local/share/bash-completion/completions/pulsefit (zsh: a folder on $fpath, file
/// _pulsefit; fish: ~/.config/fish/completions/pulsefit.fish)
#[derive(clap::Args)]
pub struct CompletionsArgs {
    /// The shell
    #[arg(value_enum)]
    shell: clap_complete::Shell,
}

/// Print the man page (roff) covering every subcommand, e.g. `pulsefit man > pulsefit.1`
#[derive(clap::Args)]
pub struct ManArgs {
    /// Write one page per command into this folder instead (pulsefit.1, pulsefit-fit.1, …)
    #[arg(long)]
    dir: Option<PathBuf>,
}

pub fn completions(a: CompletionsArgs) -> Result<()> {
    let mut cmd = super::Cli::command();
    let mut buf = Vec::new();
    clap_complete::generate(a.shell, &mut cmd, "pulsefit", &mut buf);
    emit(&buf)
}

pub fn man(a: ManArgs) -> Result<()> {
    let mut cmd = super::Cli::command().disable_help_subcommand(true);
    cmd.build();
    if let Some(dir) = a.dir {
        std::fs::create_dir_all(&dir)
            .map_err(|e| anyhow!("--dir {}: cannot create: {e}", dir.display()))?;
        clap_mangen::generate_to(cmd, &dir)
            .map_err(|e| anyhow!("--dir {}: cannot write: {e}", dir.display()))?;
        return Ok(());
    }
    let mut buf = Vec::new();
    clap_mangen::Man::new(cmd.clone()).render(&mut buf)?;
    // then each subcommand's synopsis, description and options, its headings one level down
    for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
        let name = sub.get_display_name().unwrap_or(sub.get_name()).to_string();
        buf.extend_from_slice(format!(".SH \"{}\"\n", name.to_uppercase()).as_bytes());
        let page = clap_mangen::Man::new(sub.clone());
        let mut part = Vec::new();
        page.render_synopsis_section(&mut part)?;
        page.render_description_section(&mut part)?;
        page.render_options_section(&mut part)?;
        for line in String::from_utf8_lossy(&part).lines() {
            let line = match line.strip_prefix(".SH ") {
                Some(h) => format!(".SS {h}"),
                None => line.to_string(),
            };
            buf.extend_from_slice(line.as_bytes());
            buf.push(b'\n');
        }
    }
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
