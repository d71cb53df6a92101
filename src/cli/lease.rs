//! `--lease-seconds` of `fragflow serve` and `fragflow worker`.

/// `--lease-seconds`, checked: a claim shorter than a second would be lost to a slow write.
pub fn lease_duration(seconds: f64) -> anyhow::Result<std::time::Duration> {
    anyhow::ensure!(
        seconds.is_finite() && (1.0..=86_400.0).contains(&seconds),
        "--lease-seconds must be between 1 and 86400, got {seconds}"
    );
    Ok(std::time::Duration::from_secs_f64(seconds))
}
