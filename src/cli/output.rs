//! What the commands print besides their results: progress bars and the service's log.

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what} ({{per_sec}}, eta {{eta}}) {{msg}}"
        ))
        .expect("the progress template is valid")
        .progress_chars("=> "),
    );
    bar
}

/// Logs to stderr, `fragflow=info` unless RUST_LOG says otherwise (the service, workers, and the
/// commands that train or sample, for the library's warnings).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "fragflow=info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
}
