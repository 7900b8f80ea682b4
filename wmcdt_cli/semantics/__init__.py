"""Goal-oriented semantic encoder (DESIGN 3.3, paper Sec. IV-C): f_ω, 8-bit VQ codebook, TD and
value heads, L_enc, token-importance scores, entropy-coded token lengths, checkpoints."""

from .coding import (
    entropy_bits,
    entropy_code_lengths,
    expected_length,
    smoothed_probabilities,
    token_bits,
)
from .data import collect_exploration_data, monte_carlo_returns, split_by_episode
from .encoder import SemanticEncoder
from .header import (
    HEADERS,
    HeaderParams,
    append_header,
    header_embedding,
    header_features,
    header_params,
    header_rows,
)
from .losses import (
    code_usage,
    encoder_loss,
    reconstruction_term,
    saliency,
    td_term,
    value_term,
)
from .params import VARIANTS, EncoderParams, encoder_params_from_dict
from .quantizer import Quantized, VectorQuantizer, confidence, nearest_codes, squared_distances
from .train import evaluate_encoder, load_encoder, make_batch, save_encoder, train_encoder

__all__ = [
    "HEADERS",
    "HeaderParams",
    "append_header",
    "header_embedding",
    "header_features",
    "header_params",
    "header_rows",
    "VARIANTS",
    "EncoderParams",
    "Quantized",
    "SemanticEncoder",
    "VectorQuantizer",
    "code_usage",
    "collect_exploration_data",
    "confidence",
    "encoder_loss",
    "encoder_params_from_dict",
    "entropy_bits",
    "entropy_code_lengths",
    "evaluate_encoder",
    "expected_length",
    "load_encoder",
    "make_batch",
    "monte_carlo_returns",
    "nearest_codes",
    "reconstruction_term",
    "saliency",
    "save_encoder",
    "smoothed_probabilities",
    "split_by_episode",
    "squared_distances",
    "td_term",
    "token_bits",
    "train_encoder",
    "value_term",
]
