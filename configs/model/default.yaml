# The model to fit: any registered model (`cinfer models` lists them), e.g. model.name=screw.
# A model of your own: model.name=my_package.my_models:my_model or model.name=path/to/file.py:my_model
# imports that module (which registers the model) first.  Lists of models (models=[...]) take the same names.
name: planar_relaxed
