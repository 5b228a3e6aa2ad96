//! Bearer tokens: generated from the OS random source, stored only as SHA-256 hashes,
//! resolved to a [`Principal`]; and a per-token rate limiter (token bucket).

use std::collections::HashMap;
use std::sync::Mutex;

use rand::RngCore;
use sha2::{Digest, Sha256};

/// Who a request acts as.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Principal {
    /// The admin: may act for any anchor or device.
    Admin,
    /// A registered device.
    Device(String),
    /// A registered anchor.
    Anchor(String),
}

impl Principal {
    /// True when this principal may act as device `id`.
    pub fn may_act_as_device(&self, id: &str) -> bool {
        match self {
            Principal::Admin => true,
            Principal::Device(d) => d == id,
            Principal::Anchor(_) => false,
        }
    }
    /// True when this principal may act as anchor `id`.
    pub fn may_act_as_anchor(&self, id: &str) -> bool {
        match self {
            Principal::Admin => true,
            Principal::Anchor(a) => a == id,
            Principal::Device(_) => false,
        }
    }
}

/// A new random token `tofu_<kind>_<64 hex>` (256 bits from the OS).
pub fn new_token(kind: &str) -> String {
    let mut b = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut b);
    format!("tofu_{kind}_{}", hex(&b))
}

/// A new random id `<prefix>-<12 hex>`.
pub fn new_id(prefix: &str) -> String {
    let mut b = [0u8; 6];
    rand::rngs::OsRng.fill_bytes(&mut b);
    format!("{prefix}-{}", hex(&b))
}

/// SHA-256 of a token, hex. Tokens carry 256 random bits, so a fast unsalted hash is
/// enough: the point is that a leaked database holds no usable token.
pub fn hash_token(token: &str) -> String {
    hex(&Sha256::digest(token.as_bytes()))
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The bearer token of a request: `Authorization: Bearer T`, else `?token=T`.
pub fn bearer(headers: &axum::http::HeaderMap, query_token: Option<&str>) -> Option<String> {
    headers
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(|t| t.trim().to_string())
        .or_else(|| query_token.map(str::to_string))
        .filter(|t| !t.is_empty())
}

/// Token hashes → principals, kept in memory (loaded from the store at start, updated on
/// registration).
#[derive(Debug, Default)]
pub struct TokenTable {
    by_hash: Mutex<HashMap<String, Principal>>,
}

impl TokenTable {
    /// Adds or replaces a hash; a principal that had another token loses it (rotation).
    pub fn insert(&self, hash: String, p: Principal) {
        let mut m = self.by_hash.lock().unwrap_or_else(|e| e.into_inner());
        m.retain(|_, v| *v != p || p == Principal::Admin);
        m.insert(hash, p);
    }
    /// Revokes `p`'s token, if it has one.
    pub fn remove(&self, p: &Principal) {
        let mut m = self.by_hash.lock().unwrap_or_else(|e| e.into_inner());
        m.retain(|_, v| v != p);
    }
    /// The principal of a plain token.
    pub fn lookup(&self, token: &str) -> Option<Principal> {
        let m = self.by_hash.lock().unwrap_or_else(|e| e.into_inner());
        m.get(&hash_token(token)).cloned()
    }
}

/// Token bucket per key (a token hash, a client address): `rate_per_s` sustained, bursts
/// of `burst`.
#[derive(Debug)]
pub struct RateLimiter {
    rate_per_s: f64,
    burst: f64,
    buckets: Mutex<HashMap<String, (f64, f64)>>,
}

impl RateLimiter {
    /// `rate_per_s` sustained, bursts of twice that; `rate_per_s` = 0 disables the limit.
    pub fn new(rate_per_s: f64) -> Self {
        Self::with_burst(rate_per_s, 2.0 * rate_per_s)
    }
    /// `rate_per_s` sustained, bursts of `burst` (at least 1); `rate_per_s` = 0 disables.
    pub fn with_burst(rate_per_s: f64, burst: f64) -> Self {
        Self {
            rate_per_s,
            burst: burst.max(1.0),
            buckets: Mutex::new(HashMap::new()),
        }
    }
    /// Takes one request from the bucket of `key` at time `now_s`; false when empty.
    pub fn allow(&self, key: &str, now_s: f64) -> bool {
        if self.rate_per_s <= 0.0 {
            return true;
        }
        let burst = self.burst;
        let mut m = self.buckets.lock().unwrap_or_else(|e| e.into_inner());
        if m.len() > 100_000 {
            // Bound memory: forget the buckets that have refilled by now (a full bucket is
            // what an unknown key starts with), and if that is not enough, the least
            // recently used half.
            let rate = self.rate_per_s;
            m.retain(|_, (level, last)| *level + (now_s - *last).max(0.0) * rate < burst);
            if m.len() > 100_000 {
                let mut lasts: Vec<f64> = m.values().map(|(_, last)| *last).collect();
                let mid = lasts.len() / 2;
                let (_, cut, _) = lasts.select_nth_unstable_by(mid, f64::total_cmp);
                let cut = *cut;
                m.retain(|_, (_, last)| *last > cut);
            }
        }
        let (level, last) = m.entry(key.to_string()).or_insert((burst, now_s));
        let dt = (now_s - *last).max(0.0);
        *level = (*level + dt * self.rate_per_s).min(burst);
        *last = now_s;
        if *level >= 1.0 {
            *level -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limiter_forgets_refilled_buckets_past_its_size_bound() {
        let r = RateLimiter::with_burst(1.0, 2.0);
        for i in 0..100_001 {
            assert!(r.allow(&format!("k{i}"), 0.0));
        }
        // An hour later every bucket has refilled: the next call forgets them all.
        assert!(r.allow("new", 3600.0));
        assert_eq!(r.buckets.lock().unwrap().len(), 1);
        // Buckets still in use (none refilled) lose their older half instead.
        for i in 0..100_001 {
            assert!(r.allow(&format!("j{i}"), 3600.0 + i as f64 * 1e-6));
        }
        assert!(r.allow("newer", 3600.2));
        assert!(r.buckets.lock().unwrap().len() <= 50_002);
    }

    #[test]
    fn tokens_are_random_and_hashed() {
        let a = new_token("device");
        let b = new_token("device");
        assert_ne!(a, b);
        assert!(a.starts_with("tofu_device_") && a.len() == 12 + 64);
        assert_eq!(hash_token(&a).len(), 64);
        assert_ne!(hash_token(&a), hash_token(&b));
    }

    #[test]
    fn table_rotates_tokens() {
        let t = TokenTable::default();
        t.insert(hash_token("x"), Principal::Anchor("A1".into()));
        t.insert(hash_token("y"), Principal::Anchor("A1".into()));
        assert_eq!(t.lookup("x"), None);
        assert_eq!(t.lookup("y"), Some(Principal::Anchor("A1".into())));
    }

    #[test]
    fn bucket_limits_bursts_and_refills() {
        let r = RateLimiter::new(10.0);
        let ok = (0..25).filter(|_| r.allow("k", 0.0)).count();
        assert_eq!(ok, 20);
        assert!(!r.allow("k", 0.0));
        assert!(r.allow("k", 0.15));
        assert!(r.allow("other", 0.0));
    }
}
