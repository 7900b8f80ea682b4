# Learned gate (method=wmcdt); its targets: reverse pruning with H = 1 (the one-slot value of information)
name: myopic_voi
