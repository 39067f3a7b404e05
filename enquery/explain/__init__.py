"""The paper's explainability navigation plot: a flow field of settled driving directions over
a traversal heat map, computed for all grid cells at once."""
