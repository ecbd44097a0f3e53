//! Exponential control barrier functions: ellipse barrier, Lie derivatives and their Jacobians, `K_alpha` from poles, validity bounds, constraint rows and their adjoints, intersample safety check.
