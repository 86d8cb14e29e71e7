//! Ball files (`--ball`, a session's `ballrig.ball` metadata): a file that
//! parses holds only constants within their stated ranges, and a flight
//! predicted with it ends, its landings finite.
#![no_main]
use ballrig_estimator::physics::{predict_landings, BallState, PredictOptions, Vec3};
use libfuzzer_sys::fuzz_target;
use rig::ball::{Ball, BounceKind};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(ball) = Ball::parse("fuzz.toml", text) else {
        return;
    };
    assert!(ball.refusal().is_none(), "parsed, yet out of range");
    for (key, v) in ball.values() {
        assert!(v.value.is_finite() && v.sigma.is_finite(), "{key}: {v:?}");
    }
    // A groundstroke from the baseline, with topspin.
    let state = BallState {
        p: Vec3::new(0.0, -11.0, 1.0),
        v: Vec3::new(0.5, 25.0, 4.0),
        w: Vec3::new(-150.0, 0.0, 0.0),
    };
    for bounce in [BounceKind::Slip, BounceKind::Grip] {
        let pred = predict_landings(&state, 0.0, &ball.params(bounce), &PredictOptions::default());
        for l in [pred.first, pred.second].into_iter().flatten() {
            assert!(l.p.iter().all(|x| x.is_finite()) && l.t.is_finite(), "{l:?}");
        }
    }
});
