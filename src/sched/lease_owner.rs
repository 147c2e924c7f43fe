//! Who holds a lease: this process as `host:pid:start:boot`, and whether the process behind an
//! owner string is certainly gone (so its lease can be reaped at once, uncounted).

use crate::db::Liveness;

/// This process as a lease owner: `host:pid:start:boot` — the host name, the pid, the process
/// start time in clock ticks after boot (so a recycled pid is told apart) and the boot id (so
/// leases from before a reboot are known dead).
pub fn process_identity() -> String {
    let pid = std::process::id();
    format!(
        "{}:{}:{}:{}",
        hostname(),
        pid,
        process_start_ticks(pid).unwrap_or(0),
        boot_id()
    )
}

fn boot_id() -> String {
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// Field 22 of /proc/PID/stat (after the parenthesised command name, which may hold spaces).
fn process_start_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = &stat[stat.rfind(')')? + 2..];
    after_name.split_whitespace().nth(19)?.parse().ok()
}

/// Whether the process behind a lease owner is certainly gone: it ran on this host, and either
/// the host has rebooted since, or no process with that pid and start time exists. Anything
/// else (another host, an owner written by an older kphi) is `Unknown`: only its heartbeat
/// decides.
pub fn owner_liveness(owner: &str) -> Liveness {
    let owner = owner.split('/').next().unwrap_or(owner);
    let parts: Vec<&str> = owner.rsplitn(4, ':').collect();
    let [boot, start, pid, host] = parts.as_slice() else {
        return Liveness::Unknown;
    };
    let (Ok(pid), Ok(start)) = (pid.parse::<u32>(), start.parse::<u64>()) else {
        return Liveness::Unknown;
    };
    if *host != hostname() || boot.is_empty() || start == 0 {
        return Liveness::Unknown;
    }
    if *boot != boot_id() {
        return Liveness::Dead;
    }
    match process_start_ticks(pid) {
        Some(now) if now == start => Liveness::Unknown,
        _ => Liveness::Dead,
    }
}

pub(super) fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "local".into())
}
