//! `experiment slurm`: the stages of a run as a SLURM job array. Each array task runs this
//! binary with `--shard $SLURM_ARRAY_TASK_ID/N` and the same global flags, computing its
//! share of the cells into the shared cache ([`crate::shard`]); `experiment` with the same
//! flags and no `--shard` then assembles every output from the cache. SLURM is called as the
//! `sbatch` command; no crate, no daemon of ours.

use crate::cli::{stage_command, Args, Command};
use std::fmt::Write as _;
use std::path::Path;

/// Where the script goes unless `--script` says otherwise.
pub const DEFAULT_SCRIPT: &str = "target/experiment/slurm/experiment.sbatch";

/// Quotes `s` for a POSIX shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The sbatch script for `args` (an `experiment … slurm …` command line).
///
/// # Errors
/// Not a `slurm` command, zero shards, or a stage without cells.
pub fn script(args: &Args, exe: &Path, cwd: &Path) -> Result<String, String> {
    let Some(Command::Slurm {
        shards,
        partition,
        cpus_per_task,
        time,
        stage,
        script,
        ..
    }) = &args.command
    else {
        return Err("not a `slurm` command".into());
    };
    if *shards == 0 || *cpus_per_task == 0 {
        return Err("--shards and --cpus-per-task must be at least 1".into());
    }
    stage_command(stage)?;
    let script_dir = script
        .as_deref()
        .unwrap_or(Path::new(DEFAULT_SCRIPT))
        .parent()
        .map(|d| cwd.join(d))
        .unwrap_or_else(|| cwd.to_path_buf());
    let mut s = String::from("#!/bin/bash\n");
    let _ = writeln!(s, "#SBATCH --job-name=feint-experiment");
    let _ = writeln!(s, "#SBATCH --array=0-{}", shards - 1);
    let _ = writeln!(s, "#SBATCH --cpus-per-task={cpus_per_task}");
    let _ = writeln!(
        s,
        "#SBATCH --output={}/task-%A-%a.out",
        script_dir.display()
    );
    if let Some(p) = partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    if let Some(t) = time {
        let _ = writeln!(s, "#SBATCH --time={t}");
    }
    s.push_str(
        "# Written by `experiment slurm`: every task computes its shard of the cells into the\n\
         # shared cache and writes no outputs; rerun the same command without `slurm` to assemble.\n\
         set -euo pipefail\n",
    );
    let _ = writeln!(s, "cd {}", quote(&cwd.display().to_string()));
    let mut cmd = vec![quote(&exe.display().to_string())];
    let mut flag = |name: &str, value: String| {
        cmd.push(name.to_string());
        cmd.push(quote(&value));
    };
    flag("--profile", args.profile.clone());
    flag("--configs", args.configs.display().to_string());
    flag("--zoo", args.zoo.display().to_string());
    flag("--cache", args.cache.display().to_string());
    if let Some(out) = &args.out {
        flag("--out", out.display().to_string());
    }
    flag("--threads", cpus_per_task.to_string());
    cmd.push(format!("--shard \"$SLURM_ARRAY_TASK_ID/{shards}\""));
    cmd.extend(stage.iter().map(|a| quote(a)));
    let _ = writeln!(s, "exec {}", cmd.join(" "));
    Ok(s)
}

/// Writes the script of `args` (through the atomic writer) and, with `--submit`, submits it.
/// Prints `script=<path>` and `job_id=<id>`.
///
/// # Errors
/// As [`script`]; I/O errors naming the file; `sbatch` missing or failing, with its message.
pub fn write_and_submit(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let Some(Command::Slurm {
        submit,
        script: path,
        ..
    }) = &args.command
    else {
        return Err("not a `slurm` command".into());
    };
    let cwd = std::env::current_dir()?;
    let exe = std::env::current_exe()?;
    let text = script(args, &exe, &cwd)?;
    let path = std::path::absolute(path.as_deref().unwrap_or(Path::new(DEFAULT_SCRIPT)))?;
    feint_io::write_atomic(&path, text.as_bytes())?;
    println!("script={}", path.display());
    if !submit {
        return Ok(());
    }
    let out = match std::process::Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
    {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(
                "`sbatch` is not on PATH: this machine has no SLURM client (Debian: \
                        apt-get install slurm-client); submit the script above on a cluster's \
                        login node instead"
                    .into(),
            )
        }
        Err(e) => return Err(format!("running sbatch: {e}").into()),
    };
    if !out.status.success() {
        return Err(format!(
            "sbatch {} failed: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `<job id>[;<cluster>]`.
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() {
        return Err(format!("sbatch printed no job id: {stdout:?}").into());
    }
    println!("job_id={id}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn the_script_runs_one_shard_per_array_task_with_the_global_flags() {
        let args = Args::try_parse_from([
            "experiment",
            "--profile",
            "smoke",
            "--cache",
            "/shared/cache",
            "slurm",
            "--shards",
            "4",
            "--partition",
            "debug",
            "--time",
            "01:00:00",
            "--",
            "table",
            "locomotion",
        ])
        .unwrap();
        let s = script(
            &args,
            Path::new("/opt/feint/experiment"),
            Path::new("/work/x"),
        )
        .unwrap();
        for want in [
            "#SBATCH --array=0-3\n",
            "#SBATCH --partition=debug\n",
            "#SBATCH --time=01:00:00\n",
            "#SBATCH --output=/work/x/target/experiment/slurm/task-%A-%a.out\n",
            "cd '/work/x'\n",
            "exec '/opt/feint/experiment' --profile 'smoke' --configs 'experiments/configs' --zoo \
             'experiments/zoo' --cache '/shared/cache' --threads '1' --shard \
             \"$SLURM_ARRAY_TASK_ID/4\" 'table' 'locomotion'\n",
        ] {
            assert!(s.contains(want), "missing {want:?} in:\n{s}");
        }
        let gridworld =
            Args::try_parse_from(["experiment", "slurm", "--shards", "2", "--", "gridworld"])
                .unwrap();
        let e = script(&gridworld, Path::new("/e"), Path::new("/w")).unwrap_err();
        assert!(e.contains("has no cells"), "{e}");
        let zero = Args::try_parse_from(["experiment", "slurm", "--shards", "0"]).unwrap();
        assert!(script(&zero, Path::new("/e"), Path::new("/w")).is_err());
    }
}
