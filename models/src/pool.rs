//! Backends shared by threads: a pool of `n` instances behind one [`TextBackend`] handle per user.
//!
//! A bench runs episodes on several threads. A local model is loaded once per process and shared
//! (a pool of one: the threads take turns); a remote endpoint gets at most `max_concurrency`
//! requests in flight (a pool of that many clients). Each [`PoolHandle`] counts the tokens of the
//! requests made through it in its [`Meter`], which its owner (one episode runner) keeps a clone of
//! after handing the handle to a planner.

use crate::chat::{ChatRequest, Completion, TextBackend};
use crate::BackendError;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// `n` interchangeable backends (the same model or endpoint).
pub struct BackendPool {
    name: String,
    prompt_template: Option<String>,
    free: Mutex<Vec<Box<dyn TextBackend>>>,
    returned: Condvar,
    size: usize,
}

impl BackendPool {
    /// A pool of the given instances (at least one).
    pub fn new(items: Vec<Box<dyn TextBackend>>) -> Arc<Self> {
        assert!(!items.is_empty(), "a backend pool needs an instance");
        Arc::new(Self {
            name: items[0].name(),
            prompt_template: items[0].prompt_template(),
            size: items.len(),
            free: Mutex::new(items),
            returned: Condvar::new(),
        })
    }

    /// The backend's label (its first instance's [`TextBackend::name`]).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How many requests may be in flight at once.
    pub fn size(&self) -> usize {
        self.size
    }

    /// A handle for one user (thread); its token counters start at zero.
    pub fn handle(self: &Arc<Self>) -> PoolHandle {
        PoolHandle {
            pool: Arc::clone(self),
            meter: Arc::default(),
        }
    }

    fn take(&self) -> Box<dyn TextBackend> {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(b) = free.pop() {
                return b;
            }
            free = self.returned.wait(free).unwrap_or_else(|p| p.into_inner());
        }
    }

    fn give(&self, b: Box<dyn TextBackend>) {
        self.free.lock().unwrap_or_else(|p| p.into_inner()).push(b);
        self.returned.notify_one();
    }
}

/// Tokens and requests counted through one handle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Usage {
    pub requests: u64,
    pub prompt_tokens: u64,
    pub completion_tokens: u64,
    /// Requests that ended in an error.
    pub errors: u64,
}

impl std::ops::AddAssign for Usage {
    fn add_assign(&mut self, u: Usage) {
        self.requests += u.requests;
        self.prompt_tokens += u.prompt_tokens;
        self.completion_tokens += u.completion_tokens;
        self.errors += u.errors;
    }
}

impl Usage {
    /// What was used between `earlier` and `self`.
    pub fn since(&self, earlier: &Usage) -> Usage {
        Usage {
            requests: self.requests - earlier.requests,
            prompt_tokens: self.prompt_tokens - earlier.prompt_tokens,
            completion_tokens: self.completion_tokens - earlier.completion_tokens,
            errors: self.errors - earlier.errors,
        }
    }
}

/// A handle's running [`Usage`], readable from another owner.
#[derive(Debug, Default)]
pub struct Meter {
    requests: AtomicU64,
    prompt_tokens: AtomicU64,
    completion_tokens: AtomicU64,
    errors: AtomicU64,
}

impl Meter {
    pub fn usage(&self) -> Usage {
        Usage {
            requests: self.requests.load(Ordering::Relaxed),
            prompt_tokens: self.prompt_tokens.load(Ordering::Relaxed),
            completion_tokens: self.completion_tokens.load(Ordering::Relaxed),
            errors: self.errors.load(Ordering::Relaxed),
        }
    }
}

/// One user's access to a [`BackendPool`].
pub struct PoolHandle {
    pool: Arc<BackendPool>,
    meter: Arc<Meter>,
}

impl PoolHandle {
    /// This handle's counters (shared: they keep counting after the handle is boxed away).
    pub fn meter(&self) -> Arc<Meter> {
        Arc::clone(&self.meter)
    }
}

impl TextBackend for PoolHandle {
    fn name(&self) -> String {
        self.pool.name.clone()
    }

    fn prompt_template(&self) -> Option<String> {
        self.pool.prompt_template.clone()
    }

    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let mut b = self.pool.take();
        // A panicking backend must not take its instance out of the pool for ever.
        let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| b.generate(req)));
        self.pool.give(b);
        let out = out.unwrap_or_else(|p| std::panic::resume_unwind(p));
        let m = &self.meter;
        m.requests.fetch_add(1, Ordering::Relaxed);
        match &out {
            Ok(c) => {
                let (p, k) = (c.prompt_tokens, c.completion_tokens);
                m.prompt_tokens
                    .fetch_add(p.unwrap_or(0) as u64, Ordering::Relaxed);
                m.completion_tokens
                    .fetch_add(k.unwrap_or(0) as u64, Ordering::Relaxed);
            }
            Err(_) => {
                m.errors.fetch_add(1, Ordering::Relaxed);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    /// Counts how many instances are generating at once.
    struct Probe {
        busy: Arc<AtomicUsize>,
        peak: Arc<AtomicUsize>,
    }

    impl TextBackend for Probe {
        fn name(&self) -> String {
            "probe".into()
        }
        fn generate(&mut self, _: &ChatRequest) -> Result<Completion, BackendError> {
            let now = self.busy.fetch_add(1, Ordering::SeqCst) + 1;
            self.peak.fetch_max(now, Ordering::SeqCst);
            std::thread::sleep(std::time::Duration::from_millis(5));
            self.busy.fetch_sub(1, Ordering::SeqCst);
            Ok(Completion {
                text: "ok".into(),
                prompt_tokens: Some(10),
                completion_tokens: Some(2),
            })
        }
    }

    #[test]
    fn at_most_size_requests_in_flight_and_usage_per_handle() {
        let (busy, peak) = (Arc::default(), Arc::new(AtomicUsize::new(0)));
        let items: Vec<Box<dyn TextBackend>> = (0..2)
            .map(|_| {
                Box::new(Probe {
                    busy: Arc::clone(&busy),
                    peak: Arc::clone(&peak),
                }) as Box<dyn TextBackend>
            })
            .collect();
        let pool = BackendPool::new(items);
        let req = ChatRequest {
            messages: vec![],
            options: crate::GenerateOptions::default(),
        };
        let usages: Vec<Usage> = std::thread::scope(|s| {
            let threads: Vec<_> = (0..6)
                .map(|k| {
                    let mut h = pool.handle();
                    let req = &req;
                    s.spawn(move || {
                        for _ in 0..=k {
                            h.generate(req).unwrap();
                        }
                        h.meter().usage()
                    })
                })
                .collect();
            threads.into_iter().map(|t| t.join().unwrap()).collect()
        });
        assert_eq!(
            peak.load(Ordering::SeqCst),
            2,
            "the pool's size bounds concurrency"
        );
        for (k, u) in usages.iter().enumerate() {
            let n = k as u64 + 1;
            assert_eq!(
                (u.requests, u.prompt_tokens, u.completion_tokens),
                (n, 10 * n, 2 * n)
            );
        }
    }
}
