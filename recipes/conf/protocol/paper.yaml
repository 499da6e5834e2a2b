# @package _global_
# The paper's evaluation protocol (Sec. 4.1): 100 epochs, 25 rollouts every 10 epochs; the
# reported number is the best evaluation (summary.json: best_success_rate, with num_evals =
# 10 evaluations behind it) and last_success_rate is the final one.
# Method presets that bring their own schedule (+method=dp3: DP3's 3000 epochs, rollouts
# every 200) override it, since +method comes later in the defaults list.
optim:
  epochs: 100
eval:
  every_epochs: 10
  episodes: 25
