"""Reading captures: Acclaim ASF/AMC, BVH, joint maps, into the model in :mod:`.model`."""
