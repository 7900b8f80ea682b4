# The tokens whose patch most says a crash is coming (the stage-1 event head's per-token
# score; needs encoder.event_weight > 0), as many as fit.
name: event_topk
