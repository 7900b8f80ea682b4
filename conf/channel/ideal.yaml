# Every packet arrives intact (debugging; the fading uplink arrives with its own issue).
name: ideal
