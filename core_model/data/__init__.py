"""Where samples come from: scenes and boxes, region proposals, the PFN-PIC reader, the
generated benchmarks (synth), MLU-FI samples and the training dataset. Imports model."""
