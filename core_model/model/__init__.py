"""The network and what it needs to run: config, model, region encoders, baselines,
vision backbones, tokenizer, checkpoint folders and batch padding. Imports no other part of tdu."""
