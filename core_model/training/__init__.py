"""Fine-tuning, UNITER pretraining, the Table II experiment harness and weight
initialisation from pretrained text models or UNITER. Imports model, data, scoring, runtime."""
