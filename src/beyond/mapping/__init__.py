"""Top-down mapping: the paper's 25-channel semantic map built from depth, labels and GPS+compass."""

from beyond.mapping.semantic_map import (AGENT, NUM_CHANNELS, OBSTACLE, OCCUPIED, TRAJECTORY, MapConfig, SemanticMap,
                                         category_channel)

__all__ = ["AGENT", "NUM_CHANNELS", "OBSTACLE", "OCCUPIED", "TRAJECTORY", "MapConfig", "SemanticMap",
           "category_channel"]
