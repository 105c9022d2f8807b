"""e2enav_train: PyTorch training, export and evaluation for the e2enav lidar navigation models.

Modules (run from ``models/`` as ``python -m e2enav_train.<module>``):
  preprocess  -- the one preprocessing definition the Rust runtime re-implements
  nets        -- CNN (thesis ch. 2.5) and CNN-LSTM (ch. 3.3) definitions + export-only deployment head
  data        -- dataset loader (the simulator's .npy format) and CNN-LSTM window construction
  synthetic   -- tiny synthetic dataset in the same format (tests, smoke runs)
  train       -- training CLI
  export      -- ONNX + metadata + reference fixtures
  parity      -- onnxruntime vs PyTorch check
  evaluate    -- offline evaluation figures and tables
"""

FORMAT = "e2enav-model/1"
