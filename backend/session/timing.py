"""Link-clock arithmetic the session's parts share."""

# Link clocks advance in float steps of 0.01: 0.6 may be 0.59999…, so "due at d" is
# t + TIMER_SLACK_S >= d.
TIMER_SLACK_S = 1e-6
