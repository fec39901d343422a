pub mod demo;
pub mod device;
pub mod eval;
pub mod features;
pub mod generate;
pub mod index;
pub mod inspect;
pub mod lipsync;
pub mod live;
pub mod metrics;
pub mod prepare;
pub mod synth;
pub mod train;

/// An error and its causes on one line, `a: b: c` like anyhow's `{:#}`, but a cause whose text
/// the line already holds is not repeated: library errors name their source in their own
/// message (so `to_string()` is complete) and also keep it as `source()`.
pub fn report(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    #[test]
    fn report_names_each_cause_once() {
        #[derive(Debug)]
        struct Outer {
            source: std::io::Error,
        }
        impl std::fmt::Display for Outer {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "stage: {}", self.source)
            }
        }
        impl std::error::Error for Outer {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.source)
            }
        }
        let inner = std::io::Error::other("disk on fire");
        let e = anyhow::Error::new(Outer { source: inner }).context("take.wav");
        assert_eq!(super::report(&e), "take.wav: stage: disk on fire");
    }
}
