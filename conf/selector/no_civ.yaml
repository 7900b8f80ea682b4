# Learned gate (method=wmcdt); its targets: no counterfactuals: the M_t tokens of largest critic saliency ‖∂V/∂y_n‖
name: no_civ
