name: prismatic
