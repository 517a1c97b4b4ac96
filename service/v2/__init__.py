"""The Open Inference Protocol (KServe v2): its bodies, and raw tensors to and from a detection."""
