//! The link between the page and the machine: the station's settings for it, the hold-to-run
//! watch that goes neutral on a silent link, and the limit on a connection's message rate.
//!
//! - [`StationSettings`]: the link-loss time (default 200 ms), the message budget and the
//!   bound address, checked with one line naming the setting.
//! - [`LinkWatch`]: the page sends its stick state at 25 Hz while any input is held; the server
//!   holds the last command for at most [`StationSettings::link_timeout`], then goes neutral
//!   (ISO 15817's stop on a lost link, MoveIt Servo's `incoming_command_timeout`). After a
//!   loss the command stays neutral until the page has sent a neutral command (a `release`):
//!   a link that comes back with the stick still deflected does not start motion by itself.
//! - [`MessageBudget`]: a token bucket per connection; a page that sends more than the burst
//!   (a runaway script, 2000 messages at once) is closed with a reason.

use std::net::{IpAddr, Ipv4Addr};
use std::time::{Duration, Instant};

/// The station's settings (the command line of `cargo xtask operator` sets them).
#[derive(Debug, Clone, PartialEq)]
pub struct StationSettings {
    /// The longest a command is held without a message from the page; then neutral.
    pub link_timeout: Duration,
    /// Messages a connection may send at once.
    pub burst: u32,
    /// Messages per second a connection may send on average.
    pub rate_per_s: f64,
    /// The address to bind (default 127.0.0.1: only this machine can connect).
    pub bind: IpAddr,
}

/// The page's send interval while any input is held \[s\] (the page sends at 25 Hz).
pub const PAGE_SEND_INTERVAL_S: f64 = 0.04;

impl Default for StationSettings {
    fn default() -> Self {
        Self {
            link_timeout: Duration::from_millis(200),
            // CHOICE: the page sends at most about 50 messages a second (25 Hz while held plus
            // the changes of a stick, spaced at least 20 ms); 100 a second on average and 200
            // at once leave it twice that, and close a runaway page within 200 messages.
            burst: 200,
            rate_per_s: 100.0,
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
        }
    }
}

impl StationSettings {
    /// Checks the settings.
    ///
    /// # Errors
    /// One line naming the setting and its value: a link timeout outside 100 ms to 2 s (below
    /// two of the page's send intervals the link is lost between two messages; above 2 s the
    /// stop is no stop), a burst outside 10 to 100 000 or a rate outside 10 to 100 000 per
    /// second, an unspecified bind address (0.0.0.0 or ::, whose Host could be anything).
    pub fn validate(&self) -> Result<(), String> {
        let ms = self.link_timeout.as_secs_f64() * 1e3;
        if !(100.0..=2000.0).contains(&ms) {
            return Err(format!(
                "link timeout = {ms} ms: must be 100 to 2000 ms (the page sends every {} ms while an input is held)",
                PAGE_SEND_INTERVAL_S * 1e3
            ));
        }
        if !(10..=100_000).contains(&self.burst) {
            return Err(format!(
                "message burst = {}: must be 10 to 100000",
                self.burst
            ));
        }
        if !(self.rate_per_s.is_finite() && (10.0..=100_000.0).contains(&self.rate_per_s)) {
            return Err(format!(
                "message rate = {} per s: must be 10 to 100000",
                self.rate_per_s
            ));
        }
        if self.bind.is_unspecified() {
            return Err(format!(
                "bind = {}: name one address of this machine (the station checks that every request's Host is the bound address, and an unspecified one has none)",
                self.bind
            ));
        }
        Ok(())
    }

    /// What binding [`StationSettings::bind`] exposes, in plain words: `None` for loopback.
    pub fn exposure(&self, port: u16) -> Option<String> {
        if self.bind.is_loopback() {
            return None;
        }
        Some(format!(
            "WARNING: bound to {}:{port}, not to loopback. Any device that can reach this address can load the page; \
             whoever has the printed URL (its token) can drive the arm. The traffic is plain HTTP without TLS: \
             anyone on the network path can read the token and the commands and take over. \
             Use this only on a network you trust, and keep the emergency stop of the machine itself at hand.",
            self.bind
        ))
    }
}

/// What [`LinkWatch::check`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Messages arrive, or nothing is held.
    Fine,
    /// The link was found lost just now: go neutral, tell the page and the log.
    JustLost,
}

/// What [`LinkWatch::input`] decided about a stick message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The command drives.
    Drive,
    /// Not armed (a new page, or after a lost link): the command stays neutral until a neutral
    /// one arrives; `tell` is true for the first such message, so the page hears it once.
    Neutral {
        /// Answer this one with a line.
        tell: bool,
    },
}

/// The hold-to-run watch of the driving page's link (see the module docs). Times are passed in,
/// so it is tested without sleeping.
#[derive(Debug, Clone)]
pub struct LinkWatch {
    timeout: Duration,
    last_message: Option<Instant>,
    holding: bool,
    armed: bool,
    lost: bool,
    told: bool,
}

impl LinkWatch {
    /// A watch with `timeout`, nothing held, armed.
    pub fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            last_message: None,
            holding: false,
            armed: true,
            lost: false,
            told: false,
        }
    }

    /// The timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// A stick message arrived at `now`, deflected or `neutral`.
    pub fn input(&mut self, now: Instant, neutral: bool) -> Verdict {
        self.last_message = Some(now);
        if neutral {
            self.release();
            return Verdict::Drive;
        }
        if !self.armed {
            let tell = !self.told;
            self.told = true;
            return Verdict::Neutral { tell };
        }
        self.holding = true;
        Verdict::Drive
    }

    /// Every input released (a `release` message or a neutral stick), or the page gone: nothing
    /// held, armed again.
    pub fn release(&mut self) {
        self.holding = false;
        self.armed = true;
        self.lost = false;
        self.told = false;
    }

    /// A bad message: nothing held (the command goes neutral), but not armed by it either.
    pub fn drop_hold(&mut self) {
        self.holding = false;
    }

    /// A new page drives: nothing held, and it must send a neutral command before it drives
    /// (the page does on connecting).
    pub fn new_driver(&mut self) {
        self.holding = false;
        self.armed = false;
        self.lost = false;
        self.told = false;
        self.last_message = None;
    }

    /// Whether a command is being held.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// Whether the link was lost and no neutral command has come since.
    pub fn lost(&self) -> bool {
        self.lost
    }

    /// Checks the link at `now`: a held command with no message for longer than the timeout
    /// is [`LinkState::JustLost`], once (the caller goes neutral).
    pub fn check(&mut self, now: Instant) -> LinkState {
        if self.holding {
            let silent = self
                .last_message
                .map_or(Duration::MAX, |t| now.saturating_duration_since(t));
            if silent > self.timeout {
                self.holding = false;
                self.armed = false;
                self.lost = true;
                self.told = false;
                return LinkState::JustLost;
            }
        }
        LinkState::Fine
    }
}

/// A token bucket: `burst` messages at once, refilled at `rate_per_s`.
#[derive(Debug, Clone)]
pub struct MessageBudget {
    burst: f64,
    rate_per_s: f64,
    left: f64,
    at: Instant,
}

impl MessageBudget {
    /// A full bucket at `now`.
    pub fn new(settings: &StationSettings, now: Instant) -> Self {
        Self {
            burst: f64::from(settings.burst),
            rate_per_s: settings.rate_per_s,
            left: f64::from(settings.burst),
            at: now,
        }
    }

    /// Takes one message at `now`; false when the budget is spent (close the connection).
    pub fn take(&mut self, now: Instant) -> bool {
        let dt = now.saturating_duration_since(self.at).as_secs_f64();
        self.at = now;
        self.left = (self.left + dt * self.rate_per_s).min(self.burst);
        if self.left >= 1.0 {
            self.left -= 1.0;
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
    fn a_silent_link_goes_neutral_once_and_only_a_neutral_command_rearms_it() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut w = LinkWatch::new(Duration::from_millis(200));
        // Nothing held: silence is fine.
        assert_eq!(w.check(ms(10_000)), LinkState::Fine);
        assert_eq!(w.input(ms(0), false), Verdict::Drive);
        // Messages every 40 ms keep it.
        for k in 1..10 {
            assert_eq!(w.input(ms(40 * k), false), Verdict::Drive);
            assert_eq!(w.check(ms(40 * k + 20)), LinkState::Fine);
        }
        // 200 ms after the last one still held, just past it lost, once.
        assert_eq!(w.check(ms(360 + 200)), LinkState::Fine);
        assert!(w.holding());
        assert_eq!(w.check(ms(360 + 201)), LinkState::JustLost);
        assert_eq!(w.check(ms(360 + 221)), LinkState::Fine);
        assert!(w.lost() && !w.holding());
        // The link comes back with the stick deflected: it does not drive, and says so once.
        assert_eq!(w.input(ms(700), false), Verdict::Neutral { tell: true });
        assert_eq!(w.input(ms(740), false), Verdict::Neutral { tell: false });
        assert!(!w.holding());
        // A neutral command re-arms it; then a deflection drives again.
        assert_eq!(w.input(ms(780), true), Verdict::Drive);
        assert!(!w.lost());
        assert_eq!(w.input(ms(820), false), Verdict::Drive);
        assert!(w.holding());
        // A release holds nothing: silence is fine again.
        w.release();
        assert_eq!(w.check(ms(5_000)), LinkState::Fine);
        // A new driver must send neutral first.
        w.new_driver();
        assert!(!w.lost());
        assert_eq!(w.input(ms(5_010), false), Verdict::Neutral { tell: true });
        assert_eq!(w.input(ms(5_020), true), Verdict::Drive);
        assert_eq!(w.input(ms(5_030), false), Verdict::Drive);
    }

    #[test]
    fn the_budget_takes_a_burst_then_the_rate() {
        let settings = StationSettings {
            burst: 200,
            rate_per_s: 100.0,
            ..StationSettings::default()
        };
        let t0 = Instant::now();
        let mut b = MessageBudget::new(&settings, t0);
        // 2000 at once: the first 200 pass, then none.
        let passed = (0..2000).filter(|_| b.take(t0)).count();
        assert_eq!(passed, 200);
        // 0.5 s later 50 more.
        let t1 = t0 + Duration::from_millis(500);
        assert_eq!((0..100).filter(|_| b.take(t1)).count(), 50);
        // The page's own pace (one every 20 ms for 10 s, 50 a second) never runs out.
        let mut b = MessageBudget::new(&settings, t0);
        assert!((0..500).all(|k| b.take(t0 + Duration::from_millis(20 * k))));
    }

    #[test]
    fn settings_are_checked_by_name() {
        assert_eq!(StationSettings::default().validate(), Ok(()));
        let s = StationSettings {
            link_timeout: Duration::from_millis(50),
            ..StationSettings::default()
        };
        let e = s.validate().expect_err("too short");
        assert!(e.starts_with("link timeout = 50 ms"), "{e}");
        let s = StationSettings {
            bind: "0.0.0.0".parse().expect("ip"),
            ..StationSettings::default()
        };
        assert!(s.validate().expect_err("unspecified").contains("0.0.0.0"));
        let s = StationSettings {
            burst: 1,
            ..StationSettings::default()
        };
        assert!(s.validate().expect_err("burst").contains("burst = 1"));
        assert_eq!(StationSettings::default().exposure(8080), None);
        let lan = StationSettings {
            bind: "192.0.2.7".parse().expect("ip"),
            ..StationSettings::default()
        };
        let warning = lan.exposure(8080).expect("a warning");
        assert!(
            warning.contains("192.0.2.7:8080") && warning.contains("token"),
            "{warning}"
        );
    }
}
