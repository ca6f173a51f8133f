//! A small sans-IO tracker for one RSI stream: classifies each `<Rob>` datagram by its IPOC
//! (in sequence, gap, duplicate, restart), notices replies that the next datagram overtook
//! (the controller counts those as late in its `Delay`, and stops RSI when the ETHERNET
//! object's Timeout of them come late in a row), and measures reply latency. Time is an argument (`now`, any monotonic
//! origin); nothing here reads a clock, sends or decides what to do about lateness.

use std::time::Duration;

/// How a datagram's IPOC relates to the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The first datagram of the session.
    First,
    /// IPOC advanced by exactly one step.
    InSequence,
    /// IPOC advanced by more than one step: `missed` datagrams never arrived.
    Gap {
        /// Datagrams missing between the previous one and this one.
        missed: u64,
    },
    /// The same IPOC again.
    Duplicate,
    /// IPOC went backwards (controller restarted RSI).
    Restart,
}

/// What [`Session::on_datagram`] observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobEvent {
    /// IPOC classification.
    pub arrival: Arrival,
    /// The IPOC of the previous datagram if it was never answered (now late).
    pub overtaken: Option<u64>,
}

/// Why [`Session::on_reply`] refused a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// The reply's IPOC is not the datagram awaiting an answer (a newer one arrived, or it
    /// was already answered): sending it would be late or a duplicate.
    #[error("reply for IPOC {ipoc} is not the pending one ({pending:?})")]
    NotPending {
        /// IPOC of the reply.
        ipoc: u64,
        /// IPOC awaiting an answer, if any.
        pending: Option<u64>,
    },
}

/// Counters of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionStats {
    /// Datagrams seen.
    pub datagrams: u64,
    /// Datagrams inferred missing from IPOC gaps.
    pub missed: u64,
    /// Datagrams overtaken before we answered them.
    pub late: u64,
    /// Replies accepted.
    pub replies: u64,
    /// Replies accepted but later than one cycle after their datagram.
    pub slow: u64,
    /// IPOC restarts.
    pub restarts: u64,
    /// Largest reply latency.
    pub max_latency: Duration,
    /// The controller's own late count (`Delay D`) from the last datagram that had it.
    pub controller_delay: Option<u64>,
}

/// Tracks one RSI stream.
#[derive(Debug, Clone)]
pub struct Session {
    step: u64,
    cycle: Duration,
    last: Option<u64>,
    pending: Option<(u64, Duration)>,
    consecutive_late: u64,
    stats: SessionStats,
}

impl Session {
    /// A session whose IPOC advances by `ipoc_step` per datagram (4 on KUKA hardware:
    /// a millisecond counter at 4 ms) and whose cycle is `cycle`.
    pub fn new(ipoc_step: u64, cycle: Duration) -> Session {
        Session {
            step: ipoc_step.max(1),
            cycle,
            last: None,
            pending: None,
            consecutive_late: 0,
            stats: SessionStats::default(),
        }
    }

    /// Records a datagram with `ipoc` (and its `Delay D`, if sent) received at `now`.
    pub fn on_datagram(&mut self, ipoc: u64, delay: Option<u64>, now: Duration) -> RobEvent {
        self.stats.datagrams += 1;
        if delay.is_some() {
            self.stats.controller_delay = delay;
        }
        let overtaken = self.pending.take().map(|(p, _)| p);
        if overtaken.is_some() {
            self.stats.late += 1;
            self.consecutive_late += 1;
        }
        let arrival = match self.last {
            None => Arrival::First,
            Some(last) if ipoc == last => Arrival::Duplicate,
            Some(last) if ipoc < last => {
                self.stats.restarts += 1;
                Arrival::Restart
            }
            Some(last) => {
                let steps = (ipoc - last) / self.step;
                if steps <= 1 {
                    Arrival::InSequence
                } else {
                    let missed = steps - 1;
                    self.stats.missed += missed;
                    Arrival::Gap { missed }
                }
            }
        };
        self.last = Some(ipoc);
        self.pending = Some((ipoc, now));
        RobEvent { arrival, overtaken }
    }

    /// Records that the reply for `ipoc` is being sent at `now`; returns its latency. A
    /// reply for anything but the pending datagram is refused (do not send it).
    pub fn on_reply(&mut self, ipoc: u64, now: Duration) -> Result<Duration, ReplyError> {
        match self.pending {
            Some((p, t)) if p == ipoc => {
                self.pending = None;
                let latency = now.saturating_sub(t);
                self.stats.replies += 1;
                self.stats.max_latency = self.stats.max_latency.max(latency);
                if latency > self.cycle {
                    self.stats.slow += 1;
                } else {
                    self.consecutive_late = 0;
                }
                Ok(latency)
            }
            pending => Err(ReplyError::NotPending {
                ipoc,
                pending: pending.map(|(p, _)| p),
            }),
        }
    }

    /// The IPOC awaiting a reply.
    pub fn pending(&self) -> Option<u64> {
        self.pending.map(|(p, _)| p)
    }

    /// When the pending datagram's reply is due (receive time + one cycle).
    pub fn deadline(&self) -> Option<Duration> {
        self.pending.map(|(_, t)| t + self.cycle)
    }

    /// Late cycles in a row (reset by a reply within one cycle); compare with the
    /// controller's Timeout.
    pub fn consecutive_late(&self) -> u64 {
        self.consecutive_late
    }

    /// The counters.
    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn in_sequence_gap_late_and_restart() {
        let mut s = Session::new(4, ms(4));
        assert_eq!(s.on_datagram(100, Some(0), ms(0)).arrival, Arrival::First);
        assert_eq!(s.deadline(), Some(ms(4)));
        assert_eq!(s.on_reply(100, ms(1)), Ok(ms(1)));
        assert_eq!(
            s.on_reply(100, ms(1)),
            Err(ReplyError::NotPending {
                ipoc: 100,
                pending: None
            })
        );
        assert_eq!(s.on_datagram(104, None, ms(4)).arrival, Arrival::InSequence);
        // No reply to 104: 116 overtakes it, and 108, 112 never arrived.
        let e = s.on_datagram(116, Some(1), ms(16));
        assert_eq!(e.arrival, Arrival::Gap { missed: 2 });
        assert_eq!(e.overtaken, Some(104));
        assert_eq!(s.consecutive_late(), 1);
        assert!(s.on_reply(104, ms(17)).is_err());
        // A reply later than one cycle is accepted but counted slow, and does not reset.
        assert_eq!(s.on_reply(116, ms(21)), Ok(ms(5)));
        assert_eq!(s.consecutive_late(), 1);
        assert_eq!(s.on_datagram(116, None, ms(22)).arrival, Arrival::Duplicate);
        assert_eq!(s.on_reply(116, ms(23)), Ok(ms(1)));
        assert_eq!(s.consecutive_late(), 0);
        assert_eq!(s.on_datagram(8, None, ms(30)).arrival, Arrival::Restart);
        let st = *s.stats();
        assert_eq!(
            (
                st.datagrams,
                st.missed,
                st.late,
                st.replies,
                st.slow,
                st.restarts
            ),
            (5, 2, 1, 3, 1, 1)
        );
        assert_eq!(st.max_latency, ms(5));
        assert_eq!(st.controller_delay, Some(1));
        assert_eq!(s.pending(), Some(8));
    }
}
