# Test profile: one episode, three subtasks, a shorter step limit.
defaults:
  - default
  - _self_
max_episodes: 1
max_subtasks: 3
max_steps: 60
plot_subtasks: 1
workers: 1          # in process (the tests)
