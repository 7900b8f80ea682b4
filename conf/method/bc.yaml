# Behaviour cloning of the oracle on the received tokens only (docs/tokens.md): no RL, no twin.
name: bc
label: bc-${selector.name}            # run directory name: one per selector
demo_transitions: 20000        # oracle flights with action noise, labelled with the oracle's action
train_steps: 3000
batch_size: 128
lr: 0.0003
hidden: 128
action_noise: 0.3
packet_loss: 0.1               # training-time whole-packet drops (so an empty reception is known)
confidence_temperature: 1.0    # for selector=confidence_topk
dagger_rounds: 0               # DAgger: refits on the clone's own flights, labelled by the replanning oracle
dagger_episodes: 60            # flights per DAgger round
dagger_steps: 1500             # updates after each round
