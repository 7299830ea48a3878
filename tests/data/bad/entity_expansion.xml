<?xml version="1.0"?>
<!DOCTYPE scene [
  <!ENTITY a "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa">
  <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
]>
<scene version="3.0.0">
  <shape type="rectangle" id="&b;"/>
</scene>
