# @package _global_
# The official code's protocol (lift3d/config/train_metaworld.yaml): 100 epochs, 25 rollouts
# every 5 epochs (validation_frequency_epochs: 5), best model kept. "Best" is then the best
# of 20 noisy 25-rollout estimates instead of 10, which biases it upwards; summary.json's
# num_evals says how many evaluations a best_success_rate is the maximum of.
optim:
  epochs: 100
eval:
  every_epochs: 5
  episodes: 25
