<?xml version="1.0"?>
<!DOCTYPE scene [
  <!ENTITY % remote SYSTEM "file:///etc/passwd">
  %remote;
]>
<scene version="3.0.0">
  <shape type="rectangle"/>
</scene>
