//! What the library has to say while a run goes on — a topic that stays silent, MoveIt
//! Servo's state, a mount found in TF, unreadable images counted — as events handed to
//! whoever runs it. The library never prints: the binaries print these under their own name,
//! a program using the library keeps them, shows them or drops them.

use std::fmt;
use std::sync::{Arc, Mutex};

/// How much a notice matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// Something the user should know (a handshake made, a mount found).
    Info,
    /// Something that is wrong or lost but does not end the run.
    Warning,
}

/// One event, in a line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Notice {
    pub level: Level,
    pub text: String,
}

impl fmt::Display for Notice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.level {
            Level::Info => write!(f, "{}", self.text),
            Level::Warning => write!(f, "warning: {}", self.text),
        }
    }
}

/// Where notices go: a callback shared by every thread of a run (cheap to clone).
#[derive(Clone)]
pub struct Notices(Arc<dyn Fn(Notice) + Send + Sync>);

impl Notices {
    /// Notices handed to `f`, from whichever thread has one.
    pub fn new(f: impl Fn(Notice) + Send + Sync + 'static) -> Self {
        Self(Arc::new(f))
    }

    /// Notices dropped.
    pub fn ignore() -> Self {
        Self::new(|_| {})
    }

    /// Notices kept in order, for a caller to read (and for tests).
    pub fn collect() -> (Self, Arc<Mutex<Vec<Notice>>>) {
        let kept = Arc::new(Mutex::new(Vec::new()));
        let k = kept.clone();
        (Self::new(move |n| k.lock().unwrap_or_else(|e| e.into_inner()).push(n)), kept)
    }

    pub fn say(&self, notice: Notice) {
        (self.0)(notice)
    }

    pub fn info(&self, text: impl Into<String>) {
        self.say(Notice { level: Level::Info, text: text.into() })
    }

    pub fn warn(&self, text: impl Into<String>) {
        self.say(Notice { level: Level::Warning, text: text.into() })
    }
}

impl fmt::Debug for Notices {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Notices")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notices_reach_the_caller_in_order_from_any_thread() {
        let (notices, kept) = Notices::collect();
        notices.info("first");
        let n = notices.clone();
        std::thread::spawn(move || n.warn("second")).join().unwrap();
        let kept = kept.lock().unwrap();
        assert_eq!(kept.len(), 2);
        assert_eq!(kept[0].to_string(), "first");
        assert_eq!(kept[1], Notice { level: Level::Warning, text: "second".into() });
        assert_eq!(kept[1].to_string(), "warning: second");
    }
}
