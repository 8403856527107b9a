//! Records the target triple, so that `shearsim golden check` can name the platform it ran on.
fn main() {
    println!(
        "cargo:rustc-env=SHEARSIM_TARGET={}",
        std::env::var("TARGET").unwrap_or_else(|_| "unknown".into())
    );
}
