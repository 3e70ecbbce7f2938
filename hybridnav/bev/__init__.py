"""Camera geometry, LSS lift and BEV pooling."""
